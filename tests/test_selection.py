"""The experiments layer of issue 13: the compensators 'identified_lugre' and the validation set's parts.

References written out here: the analytic bilinear LuGre of eqs 13-17 stepped in numpy on the loop's own
v_meas, commands summed by hand, indices recomputed from the recorded signals, and independent closed-loop runs
with a shifted encoder. Plus fit's snapshot and warm-start hooks and records of a compensated stage.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from lugre_torch.experiments.baselines import BlendConfig, identified_arrays, identified_prior
from lugre_torch.experiments.compensate import (CaseConfig, CommandTerm, Networks, PhaseConfig, lineup, run_case,
                                                run_cases)
from lugre_torch.experiments.selection import SelectionConfig, Validator, choose
from lugre_torch.learning.mbnn import LuGreMBNN, MBNNConfig
from lugre_torch.physics import commands as C
from lugre_torch.physics.loop import Compensator, Controller, PlantConfig, run_closed_loop
from lugre_torch.physics.metrics import indices
from lugre_torch.physics.params import drifted_table1
from lugre_torch.physics.sensors import Sensors

DT = 5e-4


def _pair(lead: float = 0.5, inputs: tuple[str, ...] = ()):
    """A start and a reversal MBNN whose priors are LuGre models other than the nominal one and whose nets add a
    correction (random output layers; with ``inputs`` also a_nn's): the MBNN and its prior alone then differ."""
    plant = PlantConfig()
    true = drifted_table1().friction
    cfg = MBNNConfig(hidden=3, input_lead=lead, inputs=list(inputs))
    start = LuGreMBNN(cfg, plant.nominal.friction, DT, True)
    reverse = LuGreMBNN(cfg, plant.nominal.friction, DT, False)
    start.use_prior(true)
    reverse.use_prior(dataclasses.replace(true, Fc=15.5, sigma1=1.6e4))
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for m in (start, reverse):
            for net in m._nets():
                net.output_layer.weight.copy_(0.05 * torch.randn(net.output_layer.weight.shape, generator=g,
                                                                 dtype=torch.float64))
            if m.a_nn is not None:
                for w in (m.a_nn.output_layer.weight, m.a_nn.linear.weight):
                    w.copy_(0.5 * torch.randn(w.shape, generator=g, dtype=torch.float64))
    return plant, start, reverse


def _analytic_friction(prior_lugre, stribeck: bool, v_in: np.ndarray, v_in_prev: np.ndarray) -> np.ndarray:
    """Eqs 13-17 for LuGre parameters p on the input velocity: z(k) = varphi z(k-1) + theta (v_k + v_{k-1}),
    T_f = phi z + sigma1 v; g(v) of eq 6 (Stribeck) or Fc."""
    p, T = prior_lugre, DT

    def g(v):
        return p.Fc + (p.Fs - p.Fc) * np.exp(-(np.abs(v) / p.vs) ** p.stribeck_exponent) if stribeck else p.Fc

    den = 1 + T / 2 * p.sigma0 * np.abs(v_in) / g(v_in)
    theta = T / 2 / den
    varphi = (1 - T / 2 * p.sigma0 * np.abs(v_in_prev) / g(v_in_prev)) / den
    phi = p.sigma0 * (1 - p.sigma1 * np.abs(v_in) / g(v_in))
    z, out = 0.0, np.zeros_like(v_in)
    for k in range(v_in.size):
        z = varphi[k] * z + theta[k] * (v_in[k] + v_in_prev[k])
        out[k] = phi[k] * z + p.sigma1 * v_in[k]
    return out


@pytest.mark.parametrize("inputs", [(), ("direction", "ripple", "position")])
def test_identified_lugre_is_the_mbnns_prior_alone_in_its_discretization(inputs):
    """'identified_lugre' on the loop's own v_meas equals eqs 13-17 for each network's prior (stepped here, with the
    MBNN's input lead and the time blend's weight), while the MBNN with its nets (and a_nn) differs from it."""
    plant, start, reverse = _pair(lead=0.5, inputs=inputs)
    priors = (identified_prior(start, None, plant.nominal.friction), identified_prior(reverse, None, plant.nominal.friction))
    comps = lineup(BlendConfig(), plant, Networks(start, reverse, priors))
    assert comps["identified_lugre"][1] is not comps["mbnn"][1]
    loop = plant.loop(Sensors(), Controller())
    case = CaseConfig("sin_2pi", 1.0, 0.0, {"reversal": [0.4, 0.6]})  # a start, a reversal, the blend in between
    run = run_case(loop, case, {k: comps[k] for k in ("mbnn", "identified_lugre")})
    res = run.res
    i = run.row("identified_lugre")
    vm = res.v_meas[i]
    prev = np.r_[vm[0], vm[:-1]]
    prev2 = np.r_[vm[0], vm[0], vm[:-2]]
    v_in, v_in_prev = vm + 0.5 * (vm - prev), prev + 0.5 * (prev - prev2)
    f0 = _analytic_friction(start.prior_lugre(), True, v_in, v_in_prev)
    f1 = _analytic_friction(reverse.prior_lugre(), False, v_in, v_in_prev)
    r = res.blend[i]
    assert r[0] == 0 and r[-1] == 1 and ((r > 0) & (r < 1)).any()
    ref = (1 - r) * f0 + r * f1
    assert np.abs(ref).max() > 15
    np.testing.assert_allclose(res.compensation[i], ref, rtol=0, atol=1e-8 * np.abs(ref).max())
    j = run.row("mbnn")
    assert np.abs(res.compensation[j] - res.compensation[i]).max() > 0.1  # the nets' correction is removed


def test_identified_prior_of_a_plain_mbnn_comes_from_its_init_report():
    plant = PlantConfig()
    plain = LuGreMBNN(MBNNConfig(hidden=3, residual=False), plant.nominal.friction, DT, False)
    assert identified_prior(plain, {}, plant.nominal.friction) is None
    prior = identified_prior(plain, {"identified": {"Fc": 16.0, "sigma0": 1.5e6, "sigma1": 1.8e4}},
                             plant.nominal.friction)
    from lugre_torch.physics import layout as L

    assert prior[L.R_FC] == 16.0 and prior[L.R_S0] == 1.5e6 and prior[L.R_S1] == 1.8e4 and prior[L.R_ON] == 1
    assert prior[L.R_FS] == plant.nominal.friction.Fs and prior[L.R_STRIBECK] == 0 and prior[L.R_T] == DT
    assert prior[L.R_DELTA] == plant.nominal.friction.stribeck_exponent == 1.0
    delta2 = LuGreMBNN(MBNNConfig(hidden=3, residual=False, stribeck_exponent=2.0), plant.nominal.friction, DT, False)
    assert identified_prior(delta2, {"identified": {"Fc": 16.0}}, plant.nominal.friction)[L.R_DELTA] == 2.0
    arrays = identified_arrays(lineup(BlendConfig(), plant, Networks(*_pair()[1:]))["mbnn"][1], (prior, prior))
    assert not arrays.w2.any() and not arrays.b2.any() and (arrays.sigma1 == 1.8e4).all()


def test_a_mixed_case_is_the_sum_of_its_commands():
    case = CaseConfig("start", 2.0, 0.0, {"start": [0.0, 0.5]}, amplitude_mm_s=20.0, rate=6.0,
                      plus=[CommandTerm("sine", 35.0, 1.0, None, 0.8)]).validate("case", DT)
    cmd = case.make(DT)
    t = C.time_grid(2.0, DT)
    a = C.motion_start(t, 20.0, 6.0)
    b = C.sine(t, 35.0, 2 * math.pi, 0.8)
    for key in ("v", "a", "x"):
        np.testing.assert_array_equal(getattr(cmd, key), getattr(a, key) + getattr(b, key))
    assert np.abs(np.gradient(cmd.x, DT) - cmd.v)[1:-1].max() < DT * np.abs(cmd.a).max()  # x' = v (a kinks)
    crossings = t[2:][np.diff(np.sign(cmd.v[1:])) != 0]  # the stage is reversed twice, inside the default windows
    np.testing.assert_allclose(crossings, [1.3965, 1.703], atol=1e-3)
    with pytest.raises(Exception, match=r"^case\.plus\.0\.command"):
        dataclasses.replace(case, plus=[CommandTerm("jump")]).validate("case", DT)
    with pytest.raises(Exception, match=r"^case\.plus\.0\.frequency_hz"):
        dataclasses.replace(case, plus=[CommandTerm("sine", 10.0, 5000.0)]).validate("case", DT)


def test_validation_score_is_the_mean_error_relative_to_none():
    """Validator.scores: at each encoder phase the mean over cases, regions and indices of E / E_none (that phase's),
    recomputed from independent single runs at each phase's offset; 'none' scores exactly 1; the score is the mean
    over the phases."""
    plant = PlantConfig()
    cases = {"a": CaseConfig("sine", 1.0, 0.0, {"start": [0.0, 0.25], "reversal": [0.4, 0.6]}, amplitude_mm_s=30.0,
                             frequency_hz=1.0),
             "b": CaseConfig("start", 0.5, 0.1, {"start": [0.1, 0.5]}, amplitude_mm_s=35.0, rate=5.0)}
    sel = SelectionConfig(cases=cases, phase_count=None)  # null: the phase config's count
    phase = PhaseConfig(count=3, seed=4)
    val = Validator(sel, plant, Sensors(), Controller(), phase)
    oracle = Compensator("observer", friction=plant.true.friction, switch=plant.stribeck)
    got, by_phase = val.scores({"none": (Compensator("none"), None), "oracle": (oracle, None)}, by_phase=True)
    assert got["none"] == 1.0 and by_phase["none"] == [1.0] * 3
    per_phase = []
    for f in phase.fractions():
        loop = plant.loop(dataclasses.replace(Sensors(), position_offset=f * Sensors().blu), Controller())
        ratios = []
        for case in cases.values():
            cmd = case.make(DT)
            res = run_closed_loop(loop, [cmd.v] * 2, [cmd.a] * 2, [cmd.x] * 2, [Compensator("none"), oracle])
            for win in case.regions.values():
                e0, e1 = (indices(res.t, res.v_ref[i], res.v[i], win) for i in (0, 1))
                ratios += [e1["emax"] / e0["emax"], e1["erms"] / e0["erms"]]
        per_phase.append(np.mean(ratios))
    np.testing.assert_allclose(by_phase["oracle"], per_phase, rtol=1e-12)
    assert got["oracle"] == pytest.approx(np.mean(per_phase), rel=1e-12)
    assert 0 < got["oracle"] < 0.2


def test_phase_fractions_are_stratified_and_seeded():
    """(i + u_i) / K: one fraction in each of the K strata of one count, reproducible from the seed; K = 1: 0."""
    f = PhaseConfig(count=8, seed=3).fractions()
    assert np.array_equal(np.floor(f * 8), np.arange(8)) and np.array_equal(f, PhaseConfig(count=8, seed=3).fractions())
    assert not np.array_equal(f, PhaseConfig(count=8, seed=4).fractions())
    assert PhaseConfig(count=1).fractions().tolist() == [0.0]
    for bad in (0, 2.5, True, 5000):
        with pytest.raises(Exception, match=r"^phase\.count"):
            PhaseConfig(count=bad).validate()


def test_case_table_holds_phase_means_and_t_intervals():
    """Each cell of a case's table: the mean of the per-phase indices of independent single runs at each phase's
    offset, and the t-interval's half-width t_{0.975, K-1} s / sqrt(K) (scipy's t quantile)."""
    from scipy import stats

    plant = PlantConfig()
    loop = plant.loop(Sensors(), Controller())
    case = CaseConfig("sin_2pi", 1.2, 0.0, {"reversal": [0.4, 0.6]})
    comps = {"none": (Compensator("none"), None),
             "oracle": (Compensator("observer", friction=plant.true.friction, switch=plant.stribeck), None)}
    phase = PhaseConfig(count=4, seed=1)
    tables, runs = run_cases(loop, {"t5": case}, comps, fractions=phase.fractions())
    cell = tables["t5"]["regions"]["reversal"]["oracle"]
    cmd = case.make(DT)
    singles = []
    for f in phase.fractions():
        shifted = plant.loop(dataclasses.replace(Sensors(), position_offset=f * Sensors().blu), Controller())
        res = run_closed_loop(shifted, cmd.v, cmd.a, cmd.x, [comps["oracle"][0]])
        singles.append(indices(res.t, res.v_ref[0], res.v[0], [0.4, 0.6]))
    for k in ("emax", "erms"):
        vals = np.array([e[k] for e in singles])
        np.testing.assert_allclose(cell[f"{k}_phases"], vals, rtol=1e-12)
        assert cell[k] == pytest.approx(vals.mean(), rel=1e-12)
        assert cell[f"{k}_ci95"] == pytest.approx(stats.t.ppf(0.975, 3) * vals.std(ddof=1) / 2, rel=1e-12)
    assert np.ptp(cell["emax_phases"]) > 0  # the phase moves the figure
    assert runs["t5"].res.v.shape[0] == 2 * 4  # every compensator at every phase in one batch


def test_mean_ci95_covers_a_known_mean_at_its_rate():
    """A synthetic case of known variance: the 95 % t-interval of n = 5 normal draws covers the true mean in
    95 % of 4000 repetitions (binomial sd 0.34 %), and its half-width is t_{0.975, 4} s / sqrt 5."""
    from scipy import stats

    from lugre_torch.physics.metrics import mean_ci95, paired

    rng = np.random.default_rng(7)
    draws = rng.normal(3.0, 0.5, (4000, 5))
    covered = 0
    for row in draws:
        m, hw = mean_ci95(row)
        covered += abs(m - 3.0) <= hw
    assert abs(covered / 4000 - 0.95) < 0.015
    m, hw = mean_ci95(draws[0])
    assert hw == pytest.approx(stats.t.ppf(0.975, 4) * draws[0].std(ddof=1) / math.sqrt(5), rel=1e-14)
    assert math.isnan(mean_ci95([1.0])[1])
    a, b = np.array([1.0, 2.0, 4.0]), np.array([2.0, 2.0, 5.0])
    assert paired(a, b, "ratio")[0] == pytest.approx(np.mean(a / b))
    assert paired(a, b, "reduction")[0] == pytest.approx(np.mean(100 * (b - a) / b))


def test_choose_keeps_the_reference_unless_better_beyond_the_interval():
    """choose: the lowest row replaces the reference only when its paired difference's interval lies below 0."""
    ref = {"setting": "ref", "score_phases": [1.0, 1.2, 0.9, 1.1]}
    noisy = {"setting": "noisy", "score_phases": [0.5, 1.5, 0.6, 1.3]}  # lower mean, the difference straddles 0
    clear = {"setting": "clear", "score_phases": [0.95, 1.15, 0.86, 1.04]}  # 4-6 % lower at every phase
    for r in (ref, noisy, clear):
        r["score"] = float(np.mean(r["score_phases"]))
    assert choose([ref, noisy]) is ref
    assert noisy["diff_vs_reference"] < 0 and not noisy["significant"]
    assert choose([dict(ref), dict(clear)])["setting"] == "clear"
    rows = [dict(ref), dict(noisy), dict(clear)]
    assert choose(rows)["setting"] == "ref"  # the lowest (noisy) is not better beyond its interval: keep the reference
    assert choose(rows, reference=2)["setting"] == "clear"


def test_simplest_unbeaten_keeps_the_simplest_that_no_row_beats_beyond_the_interval():
    """Three rows listed simplest first: C beats A beyond the interval, B is within the interval of C and not
    beyond A's. The rule takes B (the simplest that nothing beats so), where ``choose`` with A as the reference
    takes C, the lowest; the intervals are scipy's t on the paired differences. With two rows both rules agree."""
    from scipy import stats

    from lugre_torch.experiments.selection import simplest_unbeaten

    A = [1.00, 1.10, 0.90, 1.05, 0.95, 1.02]
    B = [0.75, 1.20, 0.70, 1.17, 0.73, 1.07]  # A + (-0.25, 0.10, -0.20, 0.12, -0.22, 0.05): lower, but noisy
    C = [0.91, 1.00, 0.82, 0.96, 0.85, 0.93]  # A less 0.08-0.10 at every phase

    def beats(x, y):  # x lower than y beyond the 95 % t-interval of the paired difference
        d = np.subtract(x, y)
        return d.mean() + stats.t.ppf(0.975, d.size - 1) * d.std(ddof=1) / math.sqrt(d.size) < 0

    assert beats(C, A) and not beats(B, A) and not beats(C, B) and not beats(A, B)
    rows = [{"name": n, "score": float(np.mean(x)), "score_phases": x} for n, x in zip("ABC", (A, B, C))]
    assert choose([dict(r) for r in rows])["name"] == "C"
    i = simplest_unbeaten(rows)
    assert rows[i]["name"] == "B" and not any(r["significant"] for r in rows)  # the rows are left against B
    assert rows[0]["diff_vs_reference"] == pytest.approx(np.mean(A) - np.mean(B))
    for pair, expect in (((A, C), 1), ((A, B), 0)):  # two rows: the second only if it beats the first
        two = [{"score": float(np.mean(x)), "score_phases": x} for x in pair]
        assert simplest_unbeaten([dict(r) for r in two]) == expect
        assert choose([dict(r) for r in two])["score_phases"] is pair[expect]
    inf = {"score": math.inf, "score_phases": [math.inf] * 6}
    assert simplest_unbeaten([inf, dict(rows[0]), dict(rows[2])]) == 2  # a diverged row is skipped


TINY = dict(n_train=2, n_heldout=1, duration=0.3)


def _tiny_train_config(epochs: int):
    from lugre_torch.learning.fit import TrainConfig
    from lugre_torch.learning.records import RegionConfig

    # init 'analytic': no identification (cheap); the nets correct Table 1's LuGre
    return TrainConfig(region=RegionConfig.preset("start", max_epochs=epochs, min_epochs=epochs, **TINY),
                       model=MBNNConfig(hidden=3, v_max=0.06, init="analytic"), tensorboard=False, patience=0)


def test_fit_snapshot_and_warm_start():
    """fit(snapshot=): the weights after epoch e of a longer run are those of a run of e epochs; fit(initial=):
    a run that starts from a result starts from its weights (its epoch 0) and its nominal plant."""
    from lugre_torch.learning.fit import fit

    seen = {}
    two = fit(_tiny_train_config(2), progress=False,
              snapshot=lambda e, m: seen.__setitem__(e, {k: v.clone() for k, v in m.state_dict().items()}))
    assert sorted(seen) == [0, 1, 2]
    one = fit(_tiny_train_config(1), progress=False, records=(two.train, two.heldout))
    for key, value in one.model.state_dict().items():
        torch.testing.assert_close(seen[1][key], value, rtol=0, atol=0)
    for key, value in two.model.state_dict().items():
        torch.testing.assert_close(seen[2][key], value, rtol=0, atol=0)
    first = {}
    again = fit(_tiny_train_config(1), progress=False, records=(two.train, two.heldout), initial=two,
                snapshot=lambda e, m: first.setdefault(e, {k: v.clone() for k, v in m.state_dict().items()}))
    for key, value in two.model.state_dict().items():
        torch.testing.assert_close(first[0][key], value, rtol=0, atol=0)
    assert (again.nominal.J, again.nominal.B) == (two.nominal.J, two.nominal.B)
    assert not torch.equal(again.model.state_dict()["theta_nn.output_layer.weight"],
                           two.model.state_dict()["theta_nn.output_layer.weight"])  # and it trained on
    assert again.history["initial_cost"] == pytest.approx(two.history["cost"][-1], rel=1e-12)


def test_fit_stops_select_patience_epochs_after_the_best_validation_score_and_keeps_its_weights():
    """fit(select=) with TrainConfig.select_patience = 2 and a validation score that is lowest after epoch 3 (a
    scripted sequence, so the rule is checked on its own): training stops after epoch 5 (stop_reason
    'validation'), well inside region.max_epochs, and the result holds epoch 3's weights (region=all's budget of
    200 epochs relies on this stop)."""
    import dataclasses

    from lugre_torch.learning.fit import fit

    scores = iter([5.0, 4.0, 3.0, 2.5, 2.6, 2.55, 9.0, 9.0])  # epoch 0 (the init), 1, 2, ...
    seen = {}
    cfg = dataclasses.replace(_tiny_train_config(8), select_patience=2)
    cfg = dataclasses.replace(cfg, region=dataclasses.replace(cfg.region, min_epochs=0))
    result = fit(cfg, progress=False, select=lambda model, nominal: next(scores),
                 snapshot=lambda e, m: seen.__setitem__(e, {k: v.clone() for k, v in m.state_dict().items()}))
    assert result.stop_reason == "validation" and result.epochs == 5
    assert result.history["select"] == [5.0, 4.0, 3.0, 2.5, 2.6, 2.55] and result.history["selected_epoch"] == 3
    for key, value in result.model.state_dict().items():
        torch.testing.assert_close(value, seen[3][key], rtol=0, atol=0)
    assert any(not torch.equal(seen[3][k], seen[5][k]) for k in seen[3])  # epochs 4 and 5 did move the weights


def test_fit_epochs_stopped_from_outside_is_the_run_of_that_many_epochs():
    """fit_epochs (what trains a log's folds in lockstep): stopped by ``finish(run, reason)`` after its second
    epoch, it is fit's 2-epoch run to the last digit (history, weights), with the reason sent as its stop_reason;
    driven to its end it is fit itself."""
    from lugre_torch.learning.fit import finish, fit, fit_epochs

    two = fit(_tiny_train_config(2), progress=False)
    run = fit_epochs(_tiny_train_config(4), progress=False)
    assert [next(run), next(run)] == [1, 2]
    stopped = finish(run, "validation")
    assert stopped.stop_reason == "validation" and stopped.history["cost"] == two.history["cost"]
    for key, value in two.model.state_dict().items():
        torch.testing.assert_close(stopped.model.state_dict()[key], value, rtol=0, atol=0)
    four = finish(fit_epochs(_tiny_train_config(4), progress=False))
    assert four.epochs == 4 and four.stop_reason == "max_epochs"
    assert four.history["cost"] == fit(_tiny_train_config(4), progress=False).history["cost"]


def test_records_of_a_compensated_stage():
    """record(compensator=): the region's same commands with the compensator in the loop; u is the whole force
    (controller + compensation), so the stage that knows its friction tracks far better."""
    from lugre_torch.learning.records import RegionConfig, record

    loop = PlantConfig().loop(Sensors(), Controller())
    region = RegionConfig.preset("start", **TINY)
    plain = record(loop, region)
    comp = record(loop, region, compensator=Compensator("true_friction"))
    assert plain.labels == comp.labels
    v_ref = torch.as_tensor(np.stack([c.v for c in _commands(region)]))
    err_plain, err_comp = (plain.v - v_ref).abs().max(), (comp.v - v_ref).abs().max()
    assert err_comp < 0.2 * err_plain
    # the compensated u carries the friction it cancels: on average over the motion it is the friction more
    assert float((comp.u - plain.u).abs().max()) > 10.0


def test_the_union_of_records_keeps_each_records_position_for_a_position_input_model():
    """training.round_data=union: the union of the plain and the compensated records holds every record's x_meas
    beside its u and v_meas, so a position-input model's eq 25 cost on the union is the mean of its costs on
    the two parts (equal batches and windows), and the compensated part's labels are marked."""
    from lugre_torch.experiments.reproduce import _union
    from lugre_torch.learning.objective import cost
    from lugre_torch.learning.records import RegionConfig, record

    plant = PlantConfig.preset("realistic")
    loop = plant.loop(Sensors(), Controller())
    region = RegionConfig.preset("start", **TINY)
    plain = record(loop, region)
    comp = record(loop, region, compensator=Compensator("true_friction"))
    both = _union(plain, comp)
    n = plain.u.shape[0]
    assert both.x_meas.shape == both.u.shape == (2 * n, plain.u.shape[1])
    assert torch.equal(both.x_meas[n:], comp.x_meas) and torch.equal(both.u[n:], comp.u)
    assert both.labels[n:] == [f"{s} (compensated)" for s in comp.labels]
    model = LuGreMBNN(MBNNConfig(hidden=3, inputs=["direction", "ripple", "position"]), plant.nominal.friction, DT,
                      True)
    with torch.no_grad():
        parts = [float(cost(model, plant.nominal, r)) for r in (plain, comp)]
        assert float(cost(model, plant.nominal, both)) == pytest.approx(sum(parts) / 2, rel=1e-12)


def _commands(region):
    from lugre_torch.learning.records import sample_commands

    return sample_commands(region, DT, region.n_train, region.seed)[0]


@pytest.mark.parametrize("change, field", [
    ({"training": {"rounds": -1}}, "training.rounds: must be >= 0"),
    ({"training": {"round_data": "both"}}, "training.round_data"),
    ({"training": {"round_epochs": [1, -1]}}, "training.round_epochs.1"),
    ({"training": {"tracking_rounds": -1}}, "training.tracking_rounds: must be >= 0"),
    ({"training": {"tracking_steps": []}}, "training.tracking_steps"),
    ({"training": {"tracking_steps": [0, -1]}}, "training.tracking_steps.1"),
    ({"training": {"tracking_window_s": 0.0}}, "training.tracking_window_s"),
    ({"selection": {"input_lead": [0.5, 9.0]}}, "selection.input_lead.1"),
    ({"selection": {"start_epochs": []}}, "selection.start_epochs"),
    ({"selection": {"reverse_epochs": [1, -2]}}, "selection.reverse_epochs.1"),
    ({"selection": {"indices": ["emax", "e99"]}}, "selection.indices"),
    ({"selection": {"blend_default": ["time", "space"]}}, "selection.blend_default"),
    ({"selection": {"blend_ramp": [0.0]}}, "selection.blend_ramp.0"),
    ({"selection": {"cases": {"v": {"command": "sine", "frequency_hz": 5000.0, "regions": {"r": [0.0, 1.0]}}}}},
     "selection.cases.v.frequency_hz"),
    ({"selection": {"cases": {"v": {"command": "sine", "regions": {"r": [0.5, 9.0]}}}}}, "selection.cases.v.regions.r"),
    ({"selection": {"cases": {"v": {"command": "sine"}}}}, "selection.cases.v.regions"),
    ({"selection": {"cases": {"v": {"command": "sine", "regions": {"r": [0.0, 1.0]}, "start_position": 2.0}}}},
     "selection.cases.v.start_position"),
    ({"phase": {"count": 0}}, "phase.count"),
    ({"selection": {"phase_count": 0}}, "selection.phase_count: "),
    ({"mbnn_inputs": ["direction"]}, "mbnn_inputs"),
    ({"selection": {"identify_plant": []}}, "selection.identify_plant"),
    ({"plant": {"name": "realistic"}, "mbnn_inputs": None, "model": {"harmonics": 0}}, "mbnn_inputs"),
])
def test_reproduce_config_rejects_bad_selection_settings(change, field):
    """The schema's own validation (what scripts/reproduce.py runs before anything): one ConfigError naming the key."""
    from omegaconf import OmegaConf

    from lugre_torch.errors import ConfigError
    from lugre_torch.cli.config import to_schema
    from lugre_torch.experiments.reproduce import ReproduceConfig
    from lugre_torch.learning.mbnn import MBNNConfig

    if "mbnn_inputs" in change and "inputs" in {f.name for f in dataclasses.fields(MBNNConfig)}:
        change = {"mbnn_inputs": ["no_such_input"]}  # model.inputs exists: an unknown name is the bad input
    with pytest.raises(ConfigError) as err:
        to_schema(OmegaConf.create(change), ReproduceConfig)
    assert str(err.value).startswith(field), str(err.value)


def test_a_case_from_elsewhere_on_the_guide_starts_there():
    """CaseConfig.start_position: a case from x = 33 mm is the same command run from rest at 33 mm (run_closed_loop's
    x0): the stage's positions are the run from 0 shifted by 33 mm on Table 1's plant, whose friction does not
    depend on the position (to a few encoder counts), and on the realistic plant they are not."""
    case = CaseConfig("start", 1.0, 0.0, {"start": [0.0, 0.6]}, amplitude_mm_s=35.0, rate=4.0, start_position=0.033)
    for name, same in (("table1", True), ("realistic", False)):
        plant = PlantConfig.preset(name)
        loop = plant.loop(Sensors(), Controller())
        comps = {"none": (Compensator("none"), None)}
        there = run_case(loop, case.validate("case", plant.dt), comps).res
        home = run_case(loop, dataclasses.replace(case, start_position=0.0), comps).res
        assert there.x[0, 0] == pytest.approx(0.033, abs=1e-15)
        shift = np.abs(there.x[0] - 0.033 - home.x[0]).max()
        assert (shift < 5 * Sensors().blu) if same else (shift > 1e-5), (name, shift)


@pytest.mark.parametrize("best_blend", [("time", 0.2, 0.3), ("state", 0.4, 0.6)])
def test_joint_descends_to_the_scripted_optimum_and_scores_each_blend_set_once(monkeypatch, best_blend):
    """``Selection.joint`` on scripted scores (a bowl in the epochs, lowest at start 2 / reverse 1 and at
    ``best_blend``, each phase's score the mean plus a fixed jitter): it reaches that optimum from the largest
    epochs and the state blend, and scores the blend candidates once per (epochs, current blend). With the state
    blend best, the last pass, which changes nothing, meets the epochs and blend of the pass before."""
    from lugre_torch.experiments.reproduce import Selection

    cands = [("state", 0.4, 0.6), ("time", 0.2, 0.3), ("time", 0.4, 0.6)]
    jitter = [0.001 * math.sin(i) for i in range(8)]

    def score(es, er, blend):
        return 1.0 + 0.1 * (es - 2) ** 2 + 0.1 * (er - 1) ** 2 - (0.05 if blend == best_blend else 0.0)

    def current(sel):
        return (sel.blend.default, float(sel.blend.t1), float(sel.blend.t2))

    def pair_scores(sel, start, reverse, pairs, label=""):
        b = current(sel) if sel.blend.default == "time" else cands[0]
        return [{"start_epochs": es, "reverse_epochs": er, "blend": sel._blend_label(), "score": score(es, er, b),
                 "score_phases": [score(es, er, b) + j for j in jitter]} for es, er in pairs]

    calls = []

    def blend_scores(sel, start_model, reverse_model):
        calls.append((start_model, reverse_model, current(sel)))
        values = [score(start_model, reverse_model, c) for c in cands]
        rows = [{"blend_default": d, "blend_t1": t1, "blend_t2": t2, "score": x, "score_phases": [x + j for j in jitter]}
                for (d, t1, t2), x in zip(cands, values)]
        now = current(sel)
        ref = next(i for i, c in enumerate(cands) if c == now or (c[0] == "state" and now[0] == "state"))
        return [rows[ref]] + rows[:ref] + rows[ref + 1:]

    monkeypatch.setattr(Selection, "pair_scores", pair_scores)
    monkeypatch.setattr(Selection, "blend_scores", blend_scores)
    sel = object.__new__(Selection)
    sel.blend = BlendConfig(default="state", t1=0.4, t2=0.6)

    class Run:
        def model(self, epoch):
            return epoch

    top, _, _ = sel.joint(Run(), Run(), [0, 1, 2, 5], [0, 1, 2])
    assert (top["start_epochs"], top["reverse_epochs"]) == (2, 1)
    assert (top["blend_default"], top["blend_t1"], top["blend_t2"]) == best_blend
    # one blend set per (epochs, current blend), none scored twice: the time blend's pass 2 starts from a new blend
    assert len(calls) == len(set(calls)) == (2 if best_blend[0] == "time" else 1)
