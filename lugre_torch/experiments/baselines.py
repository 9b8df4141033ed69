"""The model-based baselines of the compensation study, by the names used in results.json.

'none', 'coulomb' and 'static' use the nominal (Table 1) friction;
'nominal_observer' is the LuGre observer with it; 'oracle' is the LuGre
observer with the simulated plant's own friction (not realizable: it knows
the plant), 'oracle_lead' the same on v_meas advanced as the MBNN's input is.
"""
from __future__ import annotations

from ..learning.mbnn import MBNNConfig
from ..physics.loop import Compensator, PlantConfig


SIMPLE_COMPENSATORS = ("none", "coulomb", "static", "nominal_observer", "oracle", "oracle_lead")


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
    if name == "oracle":
        return Compensator("observer", friction=plant.simulated_stage.friction, switch=plant.stribeck)
    if name == "oracle_lead":  # the oracle on the input the MBNN sees by default (model.input_lead)
        return Compensator("observer", friction=plant.simulated_stage.friction, switch=plant.stribeck,
                           input_lead=MBNNConfig().input_lead)
    raise ValueError(name)
