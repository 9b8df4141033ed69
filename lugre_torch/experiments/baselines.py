"""The model-based baselines of the compensation study, by the names used in results.json.

'none', 'coulomb' and 'static' use the nominal (Table 1) friction;
'nominal_observer' is the LuGre observer with it; 'oracle' is the LuGre
observer with the simulated plant's own friction (not realizable: it knows
the plant), 'oracle_lead' the same on v_meas advanced as the MBNN's input is.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from ..errors import require
from ..learning.mbnn import MBNNConfig
from ..physics.loop import Compensator, PlantConfig


SIMPLE_COMPENSATORS = ("none", "coulomb", "static", "nominal_observer", "oracle", "oracle_lead")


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
        require(0 <= self.t1 < self.t2, f"{path}.t2", f"> t1 = {self.t1} >= 0", self.t2)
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


def baseline_compensator(name: str, plant: PlantConfig) -> Compensator:
    """The model-based baselines; 'oracle' is the LuGre observer with the simulated plant's true friction,
    'oracle_lead' the same on v_meas advanced as the MBNN's input is (model.input_lead)."""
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
                           input_lead=MBNNConfig().input_lead)
    raise ValueError(name)
