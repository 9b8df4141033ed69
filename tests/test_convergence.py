"""The convergence check of the phase means (experiments.convergence): its arithmetic against an independent
recomputation, and a reduced Table 4 case (a motion start) converged at the default integration against a 100x
tighter one."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import stats

from lugre_torch.experiments.compensate import CaseConfig, PhaseConfig, run_cases
from lugre_torch.experiments.convergence import compare
from lugre_torch.physics.integrate import IntegratorConfig
from lugre_torch.physics.loop import Compensator, Controller, PlantConfig
from lugre_torch.physics.sensors import Sensors


def _tables(integrator: IntegratorConfig, phase: PhaseConfig):
    plant = dataclasses.replace(PlantConfig(), integrator=integrator)
    loop = plant.loop(Sensors(), Controller())
    cases = {"table4": CaseConfig("sin_0.4pi", 0.8, 0.0, {"start": [0.0, 0.8]})}
    comps = {"none": (Compensator("none"), None),
             "oracle": (Compensator("observer", friction=plant.true.friction, switch=plant.stribeck), None)}
    return {"cases": run_cases(loop, cases, comps, fractions=phase.fractions())[0]}


def test_a_motion_start_is_converged_at_the_default_integration():
    phase = PhaseConfig(count=6, seed=2)
    default = _tables(IntegratorConfig(), phase)
    d = IntegratorConfig()
    fine = _tables(IntegratorConfig("ros2", d.tolerance / 100, 20, 200000), phase)
    out = compare(default, fine, ["none", "oracle"], 0.02)
    assert out["cells_checked"] == 4
    for r in out["rows"]:  # the arithmetic, recomputed
        a = np.asarray(default["cases"]["table4"]["regions"][r["region"]][r["compensator"]][f"{r['index']}_phases"])
        b = np.asarray(fine["cases"]["table4"]["regions"][r["region"]][r["compensator"]][f"{r['index']}_phases"])
        assert r["diff"] == pytest.approx((a - b).mean(), abs=1e-15)
        assert r["diff_ci95"] == pytest.approx(stats.t.ppf(0.975, 5) * (a - b).std(ddof=1) / np.sqrt(6), abs=1e-15)
        assert r["relative_change"] == pytest.approx(abs((a - b).mean()) / b.mean(), rel=1e-12)
        own = stats.t.ppf(0.975, 5) * b.std(ddof=1) / np.sqrt(6)
        assert r["inside_figure_interval"] == (abs((a - b).mean()) <= own)
        assert r["converged"] == (r["relative_change"] <= 0.02 and (r["relative_change"] <= 0.005
                                                                    or abs((a - b).mean()) <= r["diff_ci95"]))
    assert out["converged"], [(r["compensator"], r["index"], r["relative_change"], r["diff"], r["diff_ci95"])
                              for r in out["rows"]]
    # and a coarse integration is not: 2 equal sub-steps a sample move the oracle's motion start
    coarse = _tables(IntegratorConfig.fixed(2), phase)
    assert not compare(coarse, fine, ["none", "oracle"], 0.02)["converged"]
