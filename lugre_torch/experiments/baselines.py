"""The model-based baselines of the compensation study, by the names used in results.json.

'none', 'coulomb' and 'static' use the nominal (Table 1) friction;
'nominal_observer' is the LuGre observer with it; 'oracle' is the LuGre
observer with the simulated plant's own friction and effects, ripple included
(not realizable: it knows the plant), 'oracle_lead' the same on v_meas
advanced as the MBNN's input is; 'true_friction' feeds the true plant's own
friction and ripple at its true state at each sample instant forward (not
realizable either: the limit of a compensator that knows these forces at the
sample instants and holds them over the sample). 'identified_lugre' (``identified_arrays``) is the MBNN's prior
alone: the identified analytic LuGre in the MBNN's discretization, on the
MBNN's input.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..errors import require
from ..learning.mbnn import LuGreMBNN, MBNNConfig
from ..physics import layout as L
from ..physics.loop import Compensator, MBNNArrays, PlantConfig
from ..physics.params import LuGre


SIMPLE_COMPENSATORS = ("none", "coulomb", "static", "nominal_observer", "oracle", "oracle_lead", "true_friction")


@dataclass
class BlendParams:
    """The parameters of the two networks' blends: by time (eqs 39-40) and by the motion's state."""

    t1: float = 0.4  # s
    t2: float = 0.6  # s
    exit_velocity: Optional[float] = None  # m/s; null: the nominal Stribeck exit velocity (params.StribeckSwitch)
    standstill_velocity: float = 1e-4  # m/s
    rearm_time: float = 0.5  # s
    blend_time: Optional[float] = None  # s; null: t2 - t1
    estimate_limit_fs: float = 3.0  # clip MBNN estimates to +- this many nominal Fs (a diverged net); 0: off

    def validate(self, path: str = "blend") -> "BlendParams":
        fin = math.isfinite
        require(fin(self.t1) and self.t1 >= 0, f"{path}.t1", "finite and >= 0 (s)", self.t1)
        require(fin(self.t2) and self.t2 > self.t1, f"{path}.t2", f"finite and > t1 = {self.t1}", self.t2)
        require(self.exit_velocity is None or (fin(self.exit_velocity) and self.exit_velocity > 0),
                f"{path}.exit_velocity", "null (the nominal Stribeck exit velocity) or finite and > 0 (m/s)",
                self.exit_velocity)
        require(fin(self.standstill_velocity) and self.standstill_velocity > 0, f"{path}.standstill_velocity",
                "finite and > 0 (m/s)", self.standstill_velocity)
        require(fin(self.rearm_time) and self.rearm_time >= 0, f"{path}.rearm_time", "finite and >= 0 (s)",
                self.rearm_time)
        require(self.blend_time is None or (fin(self.blend_time) and self.blend_time > 0), f"{path}.blend_time",
                "null (t2 - t1) or finite and > 0 (s)", self.blend_time)
        require(self.estimate_limit_fs >= 0, f"{path}.estimate_limit_fs", ">= 0 (0: off)", self.estimate_limit_fs)
        return self


@dataclass
class BlendConfig(BlendParams):
    """``BlendParams`` and which blend 'mbnn' in the tables means."""

    default: str = "time"  # time | state

    def validate(self, path: str = "blend") -> "BlendConfig":
        super().validate(path)
        require(self.default in ("time", "state"), f"{path}.default", "one of 'time', 'state'", self.default)
        return self


def mbnn_compensator(kind: str, blend: BlendParams, plant: PlantConfig) -> Compensator:
    """The closed loop's MBNN compensator ``kind`` (mbnn_start | mbnn_reverse | mbnn_time | mbnn_state)."""
    exit_v = blend.exit_velocity or plant.stribeck.exit_velocity(plant.nominal.friction)
    return Compensator(kind, t1=blend.t1, t2=blend.t2, exit_velocity=exit_v,
                       standstill_velocity=blend.standstill_velocity, rearm_time=blend.rearm_time,
                       blend_time=blend.blend_time or blend.t2 - blend.t1,
                       estimate_limit=blend.estimate_limit_fs * plant.nominal.friction.Fs)


def baseline_compensator(name: str, plant: PlantConfig, input_lead: Optional[float] = None) -> Compensator:
    """The model-based baselines; 'oracle' is the LuGre observer with the simulated plant's true friction,
    'oracle_lead' the same on v_meas advanced as the MBNN's input is (``input_lead``, default model.input_lead's
    default), 'true_friction' the true plant's friction at its true state fed forward."""
    nominal = plant.nominal.friction
    if name == "none":
        return Compensator("none")
    if name == "coulomb":
        return Compensator("coulomb", friction=nominal)
    if name == "static":
        return Compensator("static", friction=nominal)
    if name == "nominal_observer":
        return Compensator("observer", friction=nominal, switch=plant.stribeck)
    true = plant.simulated_stage
    if name == "oracle":  # every effect of the true plant, ripple included, on the measured signals
        return Compensator("observer", friction=true.friction, effects=true.effects, switch=plant.stribeck)
    if name == "oracle_lead":  # the oracle on the input the MBNN sees by default (model.input_lead)
        return Compensator("observer", friction=true.friction, effects=true.effects, switch=plant.stribeck,
                           input_lead=MBNNConfig().input_lead if input_lead is None else input_lead)
    if name == "true_friction":
        return Compensator("true_friction")
    raise ValueError(name)


def identified_prior(model: LuGreMBNN, init_report: Optional[dict], nominal: LuGre) -> Optional[np.ndarray]:
    """The identified analytic LuGre of a trained MBNN as the kernel's prior vector (``layout.PRIOR``).

    A residual MBNN carries it (its ``prior`` buffer: the parameters ``identify_lugre`` found); a plain one has
    it only in its training's init report (``identified``: the re-identified parameters, the others
    ``nominal``'s, the Stribeck exponent model.stribeck_exponent's when set). None when neither holds it (init
    'analytic' or 'random' of a plain MBNN).
    """
    if model.cfg.residual:
        return model.prior.detach().cpu().numpy().copy()
    found = (init_report or {}).get("identified")
    if not found:
        return None
    p = dataclasses.replace(model.cfg.prior_friction(nominal), **{k: float(v) for k, v in found.items()})
    prior = np.zeros(L.N_PRIOR)
    prior[[L.R_FS, L.R_FC, L.R_VS, L.R_S0, L.R_S1, L.R_DELTA]] = p.Fs, p.Fc, p.vs, p.sigma0, p.sigma1, p.stribeck_exponent
    prior[L.R_STRIBECK], prior[L.R_ON], prior[L.R_T] = float(model.stribeck), 1.0, model.T
    return prior


def identified_arrays(arrays: MBNNArrays, priors: tuple[np.ndarray, np.ndarray]) -> MBNNArrays:
    """'identified_lugre': the networks of ``arrays`` with their nets' contribution removed (output layers zero),
    the prior ``priors`` (start, reversal) in their place and sigma_f its sigma1: the analytic bilinear LuGre of eqs
    13-17 for the identified parameters, stepped as the MBNN is (same input lead, same blend). The additive net
    a_nn of the extra inputs is removed too (its output layer and linear path zero): the prior has no such force."""
    prior = np.stack([np.asarray(p, dtype=np.float64) for p in priors])
    return dataclasses.replace(arrays, w2=np.zeros_like(arrays.w2), b2=np.zeros_like(arrays.b2), prior=prior,
                               sigma1=prior[:, L.R_S1].copy(), aw2=np.zeros_like(arrays.aw2),
                               ab2=np.zeros_like(arrays.ab2), alin=np.zeros_like(arrays.alin))
