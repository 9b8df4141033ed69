"""physics.layout: every vector of the compiled loop declared once, and the vectors the library builds follow it."""
from __future__ import annotations

import numpy as np
import pytest

from lugre_torch.physics import layout as L
from lugre_torch.physics.integrate import IntegratorConfig
from lugre_torch.physics.loop import Compensator, PlantConfig
from lugre_torch.physics.params import Effects, StribeckSwitch, drifted_table1
from lugre_torch.physics.plant import plant_vector
from lugre_torch.physics.sensors import Sensors
from lugre_torch.physics.loop import Controller


@pytest.mark.parametrize("layout", L.LAYOUTS, ids=lambda x: x.name)
def test_fields_tile_the_vector_without_gaps_or_overlaps(layout):
    taken = np.zeros(layout.size, dtype=int)
    for key, off in layout.offsets.items():
        taken[off:off + layout.sizes[key]] += 1
    assert (taken[layout.start:] == 1).all() and (taken[:layout.start] == 0).all()
    consts = layout.constants()
    assert consts[f"N_{layout.name}"] == layout.size
    for key, off in layout.offsets.items():  # the published constants are the declaration's offsets
        assert getattr(L, f"{layout.prefix}_{key}") == off == consts[f"{layout.prefix}_{key}"]


def test_a_compensator_row_is_a_plant_vector_then_the_blend():
    assert L.COMPENSATOR.start == L.PLANT.size
    assert L.N_COMP == L.N_PLANT + len(L.COMPENSATOR.offsets)


def test_vector_sets_named_fields_and_refuses_too_many_values():
    v = L.PLANT.vector(J=5.37, RIPPLE=[1.5, 0.6])
    assert v.shape == (L.N_PLANT,) and v[L.P_J] == 5.37
    assert list(v[L.P_RIPPLE:L.P_RIPPLE + L.N_RIPPLE]) == [1.5, 0.6, 0.0, 0.0]
    with pytest.raises(ValueError, match="RIPPLE holds at most 4"):
        L.PLANT.vector(RIPPLE=[1.0] * 5)
    with pytest.raises(ValueError, match="declared twice"):
        L.Layout("T", "T", ["A", "A"])


def test_the_plant_vector_holds_each_parameter_at_its_declared_offset():
    """plant.plant_vector against the declaration, field by field, on a stage whose every value differs."""
    stage = drifted_table1()
    stage.effects = Effects(ripple_amplitude=[1.5, 0.6], ripple_phase=[0.1, 1.0], pitch=0.024, coulomb_variation=0.08,
                            coulomb_wavelength=0.06, negative_coulomb=0.88, negative_static=0.94, drift_rate=-0.02)
    sw = StribeckSwitch(mode="paper", rearm_time=0.01)
    p, f = plant_vector(stage, sw), stage.friction
    expect = {"J": stage.J, "B": stage.B, "FS": f.Fs, "FC": f.Fc, "VS": f.vs, "S0": f.sigma0, "S1": f.sigma1,
              "S2": f.sigma2, "DELTA": f.stribeck_exponent, "MODE": 1.0, "VEXIT": sw.exit_velocity(f),
              "VSTILL": sw.standstill_velocity, "REARM": 0.01, "CVAR": 0.08, "CWAVE": 0.06, "NEGC": 0.88,
              "NEGS": 0.94, "DRIFT": -0.02, "PITCH": 0.024}
    for key, value in expect.items():
        assert p[L.PLANT.offsets[key]] == pytest.approx(value, rel=1e-15), key
    assert list(p[L.P_RIPPLE:L.P_RIPPLE + 2]) == [1.5, 0.6] and list(p[L.P_RIPPLE_PHASE:L.P_RIPPLE_PHASE + 2]) == [0.1, 1.0]
    assert p.shape == (L.N_PLANT,)


def test_the_controller_and_integrator_vectors_have_their_declared_sizes():
    loop = PlantConfig().loop(Sensors(), Controller())
    c = loop.controller_vector()
    assert c.shape == (L.N_CTRL,) and c[L.C_BLU] == Sensors().blu and c[L.C_ESTIMATOR] == 1.0
    assert IntegratorConfig().vector().shape == (L.N_INTEG,)
    row = Compensator("mbnn_time", t1=0.3, t2=0.4).row()
    assert row.shape == (L.N_COMP,) and (row[L.Q_T1], row[L.Q_T2]) == (0.3, 0.4)
