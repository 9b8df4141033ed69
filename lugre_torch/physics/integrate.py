"""How the real plant is integrated over one servo sample: the solver settings and the step controller.

The stage (eq 1 with LuGre bristles, sigma0 |v| / g ~ 1e4 1/s) is integrated over each sample [t_k, t_k + dt),
force held, by the L-stable Rosenbrock method ROS2 (``_kernels.ros2_step``; its torch twin, the tests' reference,
in ``tests/references/plant_torch.py``).
Three methods (``plant.integrator.method``):

- ``ros2``: ROS2 whose W holds the bristles' slope dz'/dv (``_kernels.zdot_slope``, near the Jacobian: steady
  sliding is then not taken for a stiff direction, ~6x fewer steps than with dz'/dv = 1), with its embedded
  first-order solution y + h k1; the difference of the two, e = h (k1 + k2) / 2, estimates the local error
  (O(h^2)). The scaled error err = max(|e_x| / (tol ERR_X), |e_v| / (tol ERR_V), |e_z| / (tol Fc / sigma0)); a
  step is accepted when err <= 1 and the second-order solution is kept (local extrapolation). The next step is
  the PI controller's (Gustafsson 1991) h_new = h min(FAC_MAX, max(FAC_MIN, SAFETY err^-PI_KI err_prev^PI_KP)),
  a rejected step is retried at h max(FAC_MIN, SAFETY err^-(1/ORDER)); steps are at most dt / substeps, the
  controller's h and err_prev carry over from sample to sample, and the last step of a sample lands on t_k + dt.
- ``ros2_doubling``: W with dz'/dv = 1 (a frozen); each step taken once and as two halves, their difference / 3
  the halves' error (three solves per accepted step), steps restart at dt / substeps every sample (a reference
  for ``ros2``).
- ``fixed``: ``substeps`` equal ROS2 steps with dz'/dv = 1 in W (bounded at any step size), no error control.

The error scales: ERR_X is the tightest because near a velocity zero crossing the stage creeps ~1 encoder
count per sample, and an error in x moves the instant a count flips by error / v.
These constants are the only copies: the compiled kernels and the torch twin both read them from here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import require
from .layout import INTEGRATOR

METHODS = {"ros2": 0, "ros2_doubling": 1, "fixed": 2}  # the kernels' method codes (I_METHOD)
ERR_X, ERR_V = 1e-7, 1e-6  # m, m/s: error scales of x and v
ERR_Z = 1.0  # z's error scale in units of Fc / sigma0 (the Coulomb deflection)
ORDER = 2  # the error estimate is O(h^ORDER): exponent 1 / ORDER of an elementary controller
SAFETY = 0.9  # the factor on the step the error model predicts
FAC_MIN, FAC_MAX = 0.2, 4.0  # a new step is at least FAC_MIN and at most FAC_MAX x the last one
# the PI controller's exponents on err and on err_prev: in log h_{n+1} = log h_n - KI log e_n + KP log e_{n-1}
# the integral gain KI - KP = 0.25 and the proportional gain KP = 0.25 (ORDER x each 0.5, inside the stable
# range of PI step control); these values let the kernel use square roots instead of a log and an exp per step
PI_KI, PI_KP = 0.5, 0.25
ERR_FLOOR = 1e-6  # the smallest scaled error the controller uses (an exact step would otherwise grow h by FAC_MAX)
MAX_HALVINGS = 20  # ros2_doubling: the smallest step is dt / substeps / 2^20
DOUBLING_FAC_MAX = 2.0  # ros2_doubling: the largest growth of a step
@dataclass
class IntegratorConfig:
    """The real plant's integration over a servo sample (the module docstring has the rule).

    tolerance: the scaled local error bound (ros2, ros2_doubling); substeps: the most sub-steps per sample under
    error control (steps of at most dt / substeps) and the count of ``fixed``; max_steps: the budget of ROS2 steps
    in one sample, beyond which a run stops with an error that names the tolerance.
    """

    method: str = "ros2"
    # the fastest tolerance of 1, 0.3, 0.1 at which the Table 2-5 phase means of the MBNN converge (docs/benchmarks.md)
    tolerance: float = 0.1
    substeps: int = 1
    max_steps: int = 20000

    def validate(self, path: str = "plant.integrator") -> "IntegratorConfig":
        require(self.method in METHODS, f"{path}.method", f"one of {', '.join(METHODS)}", self.method)
        require(isinstance(self.tolerance, (int, float)) and not isinstance(self.tolerance, bool)
                and math.isfinite(self.tolerance) and self.tolerance > 0, f"{path}.tolerance", "> 0 and finite",
                self.tolerance)
        for key in ("substeps", "max_steps"):
            value = getattr(self, key)
            require(isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
                    and math.isfinite(value) and int(value) == value and value >= 1, f"{path}.{key}",
                    "an integer >= 1", value)
        return self

    @staticmethod
    def fixed(substeps: int) -> "IntegratorConfig":
        """``substeps`` equal ROS2 steps per sample, no error control."""
        return IntegratorConfig(method="fixed", substeps=substeps)

    def vector(self) -> np.ndarray:
        """The kernels' integrator vector (``layout.INTEGRATOR``): the settings, then the controller's constants
        (passed at run time: a compiled kernel's cache does not see another module's globals change)."""
        self.validate()
        return INTEGRATOR.vector(METHOD=METHODS[self.method], TOL=self.tolerance, SUBSTEPS=int(self.substeps),
                                 MAXSTEPS=int(self.max_steps), ERRX=ERR_X, ERRV=ERR_V, SAFETY=SAFETY, FACMIN=FAC_MIN,
                                 FACMAX=FAC_MAX, KI=PI_KI, KP=PI_KP, FLOOR=ERR_FLOOR, ORDER=ORDER,
                                 HALVINGS=MAX_HALVINGS, DFACMAX=DOUBLING_FAC_MAX, ERRZ=ERR_Z)
