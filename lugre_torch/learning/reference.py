"""The benchmark's reference model ``coulomb_viscous``, identified by inverse-model least squares.

force = M ddq + Fv dq + Fc sign(dq) + offset (EMPS, Janot et al. 2019): the position low-passed by a
4th-order Butterworth filter at ``cutoff_hz`` forward and back (zero phase), dq and ddq by central
differences, every ``decimation``-th sample kept, and the four parameters by linear least squares
against the applied force. The first and last ``decimation`` samples are left out: there the
filter's start-up and the one-sided differences are not the record's motion.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .data import zero_phase_velocity


@dataclass
class CoulombViscous:
    """Rigid body with Coulomb + viscous friction and a constant force offset (SI)."""

    M: float  # kg
    Fv: float  # N s/m
    Fc: float  # N
    offset: float  # N

    def friction(self, v):
        """The friction force Fc sign(v) (the viscous term is the plant's B = Fv)."""
        return self.Fc * np.sign(v)

    def force(self, a: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The inverse model: the force that makes the measured motion (a, v)."""
        return self.M * a + self.Fv * v + self.friction(v) + self.offset


def identify_coulomb_viscous(q: np.ndarray, force: np.ndarray, dt: float, cutoff_hz: float = 100.0,
                             decimation: int = 10) -> tuple[CoulombViscous, float]:
    """Least-squares (M, Fv, Fc, offset) on a record span; also its relative force error (%) on the kept samples."""
    v, a = zero_phase_velocity(q, dt, cutoff_hz)
    keep = slice(decimation, q.shape[0] - decimation, decimation)
    X = np.stack([a, v, np.sign(v), np.ones_like(v)], axis=1)[keep]
    y = force[keep]
    theta = np.linalg.lstsq(X, y, rcond=None)[0]
    err = 100.0 * np.linalg.norm(y - X @ theta) / np.linalg.norm(y)
    return CoulombViscous(*map(float, theta)), float(err)
