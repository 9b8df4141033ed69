"""Blocked cross-validation on a log (``data.folds``) and the physicality of the friction beyond the record.

References: a synthetic closed-loop log of the data path's own record loop whose friction law is known
(Coulomb 20 N with a force ripple of 3 N at a 2.5 mm pitch), offered candidates of which exactly one has
the inputs that law needs; the fold rule must pick it over the simpler velocity-only model and over a
ripple of the wrong pitch, and on the same log without the ripple it must keep the simpler model. The
epoch rule on hand-made fold curves; the physicality check on a trained model and on a broken one.
"""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import scriptrun
from lugre_torch.errors import ConfigError
from lugre_torch.experiments.train import choose_epoch, window_log_ratios
from lugre_torch.learning import data as D
from lugre_torch.learning import log_training as LT
from lugre_torch.physics import layout as L
from lugre_torch.physics.record_loop import RecordPlant, run_record_loop

ROOT = Path(__file__).resolve().parents[1]
PITCH = 2.5e-3  # m, the synthetic ripple's pitch


def synthetic_log(path: Path, n: int = 9000, ripple: float = 3.0, dt: float = 1e-3) -> None:
    """A closed-loop log of the record loop (J 95 kg, B 200 N s/m, offset -3 N, EMPS's controller) with the
    friction 20 tanh(v / 1 mm/s) + ripple sin(2 pi q / PITCH) N, EMPS's kinematics (a 0.254 m stroke, 6.24 s
    period), saved as EMPS's variables."""
    t = np.arange(n) * dt
    qg = 0.127 * (1 - np.cos(2 * np.pi * t / 3.12))
    plant = RecordPlant(95.0, 200.0, -3.0, 160.18, 243.45, 35.15, 10.0, dt)
    law = lambda v, vp, s, q: (20.0 * torch.tanh(v / 1e-3) + ripple * torch.sin(2 * np.pi * q / PITCH), s)  # noqa: E731
    res = run_record_loop(plant, torch.as_tensor(qg[None]), torch.zeros(1, 3, dtype=torch.float64),
                          torch.zeros(1, dtype=torch.float64), law)
    np.savez(path, t=t, qm=res.q[0].numpy(), qg=qg, vir=res.force[0].numpy() / 35.15, gtau=35.15, kp=160.18,
             kv=243.45)


def lugre_log(path: Path, presliding: float, n: int = 15000, dt: float = 1e-3) -> None:
    """``synthetic_log``'s loop and kinematics with a LuGre friction (Fc = Fs = 20 N, sigma1 = 0) whose bristle
    stiffness puts the pre-sliding range Fc / sigma0 at ``presliding`` (m), discretized as the model is (eqs 13-17)."""
    from lugre_torch.physics.friction import bilinear_coefficients
    from lugre_torch.physics.params import LuGre

    t = np.arange(n) * dt
    qg = 0.127 * (1 - np.cos(2 * np.pi * t / 3.12))
    plant = RecordPlant(95.0, 200.0, -3.0, 160.18, 243.45, 35.15, 10.0, dt)
    p = LuGre(Fs=20.0, Fc=20.0, vs=1e-3, sigma0=20.0 / presliding, sigma1=0.0, sigma2=0.0)

    def law(v, vp, z, q):
        theta, varphi, phi = bilinear_coefficients(v, vp, dt, p, False)
        z = varphi * z + theta * (v + vp)
        return phi * z, z

    zero = torch.zeros(1, dtype=torch.float64)
    res = run_record_loop(plant, torch.as_tensor(qg[None]), torch.zeros(1, 3, dtype=torch.float64), zero, law, zero)
    np.savez(path, t=t, qm=res.q[0].numpy(), qg=qg, vir=res.force[0].numpy() / 35.15, gtau=35.15, kp=160.18,
             kv=243.45)


def data_config(path: Path, **kw) -> D.DataConfig:
    from omegaconf import OmegaConf

    cfg = OmegaConf.merge(OmegaConf.structured(D.DataConfig), OmegaConf.load(ROOT / "configs" / "data" / "emps.yaml"),
                          {"path": str(path), "model_candidates": [], **kw})
    return OmegaConf.to_object(cfg)


def train(log: Path, run_dir: Path, *extra: str):
    env = {**os.environ, "PYTHONWARNINGS": "ignore", "OMP_NUM_THREADS": "1"}
    return scriptrun.run([sys.executable, str(ROOT / "scripts" / "train.py"), "data=emps", "region=all",
                          f"data.path={log}", "data.folds=3", "region.max_epochs=3", "model.hidden=4",
                          "model.identify_plant=false", "tensorboard=false", "threads=1", f"hydra.run.dir={run_dir}",
                          *extra], cwd=ROOT, env=env, timeout=600)


CANDIDATES = ("data.model_candidates=[{},{inputs: [ripple], pitch: 0.0025, harmonics: 1, net_inputs: []},"
              "{inputs: [ripple], pitch: 0.007, harmonics: 1, net_inputs: []}]")


@pytest.fixture(scope="module")
def ripple_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("folds")
    log = tmp / "ripple.npz"
    synthetic_log(log)
    proc = train(log, tmp / "run", CANDIDATES)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return log, tmp / "run", json.loads((tmp / "run" / "metrics.json").read_text())


@pytest.mark.slow
def test_folds_pick_the_candidate_with_the_true_friction_law_and_evaluate_records_them(ripple_run, tmp_path):
    """The log's friction has a 2.5 mm ripple: the candidate that reads sin/cos of 2 pi q / 2.5 mm must win over
    the velocity-only model (the reference: only by more than the paired interval over the 3 folds) and over
    the 7 mm ripple; then it is retrained on the whole span, and evaluate.py's evaluation.json holds the folds."""
    log, run_dir, metrics = ripple_run
    sel = metrics["log"]["model_selection"]
    assert sel["folds"] == 3 and sel["chosen"] == 1, json.dumps(sel, indent=1)[:3000]
    right, plain, wrong = (sel["candidates"][i] for i in (1, 0, 2))
    assert right["significant"] and right["diff_vs_reference"] + right["diff_ci95"] < 0
    assert all(len(c["fold_scores"]) == 3 for c in sel["candidates"])
    assert right["mean_fold_score"] < wrong["mean_fold_score"] and right["mean_fold_score"] < plain["mean_fold_score"]
    assert all(a < b for a, b in zip(right["fold_scores"], plain["fold_scores"]))  # fold by fold
    assert metrics["inputs"] == ["ripple"]  # the retrained checkpoint is the chosen candidate's
    assert sel["retrain"]["epochs"] == right["selected_epoch"]
    ck = torch.load(run_dir / "checkpoint.pt", weights_only=True)
    assert len(ck["history"]["cost"]) == max(right["selected_epoch"], 1)  # the retrain runs exactly the chosen epochs
    # the correction holds up to the training span's peak speed (data.correction_span 1), as the log measures it
    prep = LT.prepare(data_config(log), "all")
    peak = float(np.max(np.abs(prep.log.v[slice(*prep.train_span)])))
    assert float(ck["state_dict"]["prior"][L.R_SPAN]) == pytest.approx(peak, rel=1e-12) and peak > 0.05
    # the varphi correction is off below one position step per sample (data.rest_counts 1), the log's smallest
    steps = np.abs(np.diff(prep.log.q[slice(*prep.train_span)]))
    count = float(np.min(steps[steps > 0]))
    assert float(ck["state_dict"]["prior"][L.R_REST]) == pytest.approx(count / prep.log.dt, rel=1e-12) and count > 0
    assert ck["history"].get("selected_epoch", 0) == right["selected_epoch"] or right["selected_epoch"] == 0
    env = {**os.environ, "PYTHONWARNINGS": "ignore", "OMP_NUM_THREADS": "1"}
    proc = scriptrun.run([sys.executable, str(ROOT / "scripts" / "evaluate.py"), f"checkpoint={run_dir / 'checkpoint.pt'}",
                          "data=emps", f"data.path={log}", "plots=false", f"hydra.run.dir={tmp_path / 'ev'}"], cwd=ROOT,
                         env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ev = json.loads((tmp_path / "ev" / "evaluation.json").read_text())
    folds = ev["selection"]
    assert folds["chosen"] == 1 and [c["fold_scores"] for c in folds["candidates"]] == \
        [c["fold_scores"] for c in sel["candidates"]]
    assert ev["physicality"]["mbnn"]["finite"]
    md = (tmp_path / "ev" / "evaluation.md").read_text()
    assert "Physicality" in md and ("mbnn physical" in md) == ev["physicality"]["mbnn"]["physical"]


@pytest.mark.slow
def test_folds_keep_the_simpler_model_when_the_other_is_not_better(tmp_path):
    """The same log without the ripple: the ripple candidate cannot do better than the velocity-only model
    beyond the folds' interval, so the simpler (listed first) is kept."""
    log = tmp_path / "plain.npz"
    synthetic_log(log, ripple=0.0)
    proc = train(log, tmp_path / "run", "data.model_candidates=[{},{inputs: [ripple], pitch: 0.0025, harmonics: 1, "
                 "net_inputs: []}]")
    assert proc.returncode == 0, proc.stderr[-3000:]
    sel = json.loads((tmp_path / "run" / "metrics.json").read_text())["log"]["model_selection"]
    assert sel["chosen"] == 0, json.dumps(sel, indent=1)[:3000]
    assert not sel["candidates"][1]["significant"]


@pytest.mark.slow
@pytest.mark.parametrize("presliding, identified", [(3e-4, True), (1e-5, False)])
def test_sigma0_rule_identifies_sigma0_only_where_the_folds_resolve_it(tmp_path, presliding, identified):
    """The prior rule on a log with a known LuGre: with 0.3 mm of pre-sliding (the nominal sigma0 assumes 10 um,
    30x too stiff) the identified sigma0 must win beyond the paired interval over the folds' 11 validation
    windows; with 10 um (the nominal's own) the nominal must be kept. Measured: -0.67 +- 0.43 and +1.06 +- 0.69
    (ln of window cost, identified minus nominal); with 10 um identify_lugre puts sigma0 at 9e4 N/m, 21x too soft."""
    from dataclasses import replace

    from lugre_torch.experiments.train import _PlantRules
    from lugre_torch.learning.fit import TrainConfig
    from lugre_torch.learning.records import RegionConfig

    log = tmp_path / "lugre.npz"
    lugre_log(log, presliding)
    d = data_config(log, folds=3)
    prep = LT.prepare(d, "all")
    cfg = TrainConfig()
    cfg = LT.training_config(replace(cfg, data=d, region=RegionConfig.preset("all"),
                                     model=replace(cfg.model, identify_plant=False)), prep)
    c, record = _PlantRules(prep).by_folds(cfg)
    rule = record["sigma0"]
    assert c.model.identify_sigma0 is identified and rule["identify_sigma0"] is identified, rule
    assert len(rule["sigma0_identified"]) == 3 and sum(map(len, rule["window_costs_nominal_sigma0"])) >= 9
    assert rule["sigma0_nominal"] == pytest.approx(prep.reference.Fc / 1e-5, rel=1e-12)
    if identified:
        assert rule["diff_vs_reference"] + rule["diff_ci95"] < 0
    else:
        assert rule["diff_vs_reference"] + rule["diff_ci95"] >= 0
    off = replace(cfg, model=replace(cfg.model, identify_sigma0=False))
    assert _PlantRules(prep).by_folds(off) == (off, None)  # false: no rule, the nominal


def test_epoch_rule_takes_the_fewest_epochs_the_best_does_not_beat_beyond_the_interval():
    """Fold curves (cost after e epochs): epoch 3 has the lowest mean, but epoch 2 is within the paired interval
    of it (the folds disagree on the sign of 3 - 2), and every fold is clearly better at 2 than at 1: epoch 2.
    With folds that agree on the small gain of 3 over 2, epoch 3."""
    curves = [[1.0, 0.6, 0.40, 0.38], [1.1, 0.7, 0.45, 0.46], [0.9, 0.5, 0.35, 0.33]]
    e, rows = choose_epoch(curves)
    assert e == 2
    assert rows[3]["score"] < rows[2]["score"] and not rows[3]["significant"]
    agree = [[1.0, 0.6, 0.40, 0.38], [1.1, 0.7, 0.45, 0.43], [0.9, 0.5, 0.35, 0.33]]
    assert choose_epoch(agree)[0] == 3
    noisy = [[1.0, 0.2], [1.0, 1.9], [1.0, 0.3]]  # the mean falls, the folds do not agree: epoch 0
    assert choose_epoch(noisy)[0] == 0
    # the folds ran different lengths: only the epochs every fold reached count
    assert len(choose_epoch([[1.0, 0.5, 0.1], [1.0, 0.5]])[1]) == 2


def test_epoch_rule_is_not_held_early_by_a_best_epoch_whose_interval_is_wide():
    """Epoch 2 beats epoch 1 on every fold (a gain of 0.1 +- 0.01); epoch 3 has the lowest mean but the folds
    disagree wildly, so against epoch 1 its paired interval holds 0. The rule takes the fewest epochs that no
    other epoch beats beyond its interval: epoch 2 (not 1, which only the best-scoring epoch was asked about),
    the intervals as scipy's t gives them."""
    from scipy import stats

    curves = [[1.0, 0.60, 0.50, 0.05], [1.0, 0.60, 0.51, 0.85], [1.0, 0.60, 0.49, 0.45]]

    def beats(a, b):  # epoch a below epoch b beyond the 95 % t-interval of the paired per-fold difference
        d = np.array([c[a] - c[b] for c in curves])
        return d.mean() + stats.t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d)) < 0

    assert beats(2, 1) and not beats(3, 1) and not beats(3, 2)
    assert np.mean([c[3] for c in curves]) < np.mean([c[2] for c in curves])  # epoch 3 scores best
    e, rows = choose_epoch(curves)
    assert e == 2 and not any(r["significant"] for r in rows)


def test_folds_train_in_lockstep_and_stop_on_their_mean_score():
    """train_folds on three folds whose validation scores are scripted: fold 0's own score is lowest after epoch
    1 (its own patience of 2 would stop it at epoch 3), but the folds' mean falls until epoch 4. Every fold
    trains to epoch 6 = 4 + select_patience, and each fold's costs are those of the same run alone (a fold's
    lockstep neighbours do not touch it)."""
    import dataclasses

    from lugre_torch.experiments.train import train_folds
    from lugre_torch.learning.fit import fit
    from test_selection import _tiny_train_config

    scripted = [[1.0, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3],  # fold 0: its best at epoch 1
                [1.0, 0.9, 0.8, 0.6, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8],
                [1.0, 0.9, 0.8, 0.7, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]]
    means = np.mean(scripted, axis=0)
    assert int(np.argmin(means)) == 4 and int(np.argmin(scripted[0])) == 1

    def fit_of(c, fold):
        per_window, scores = [], iter(scripted[fold])

        def select(model, nominal):
            s = next(scores)
            per_window.append([s, s])  # two windows of equal cost
            return s

        return {"select": select}, per_window

    cfg = dataclasses.replace(_tiny_train_config(9), select_patience=2)
    cfg = dataclasses.replace(cfg, region=dataclasses.replace(cfg.region, min_epochs=0))
    out = train_folds(cfg, [0, 1, 2], fit_of)
    assert [r.epochs for r, _ in out] == [6, 6, 6] and all(r.stop_reason == "validation" for r, _ in out)
    assert [len(w) for _, w in out] == [7, 7, 7]
    alone = fit(dataclasses.replace(cfg, region=dataclasses.replace(cfg.region, max_epochs=6)), progress=False)
    assert all(r.history["cost"] == alone.history["cost"] for r, _ in out)


def test_epoch_rule_pairs_the_windows_of_every_fold():
    """Three folds that all gain (0.20, 0.50, 0.05) but by unequal amounts: the per-fold paired interval, 2
    degrees of freedom, cannot resolve it (epoch 0). Paired over their 4 windows each (spread 0.01 around the
    fold's mean), the same gain is resolved (epoch 1); both intervals as scipy's t gives them."""
    from scipy import stats

    gains = [0.20, 0.50, 0.05]
    curves = [[1.0, 1.0 - g] for g in gains]
    spread = np.array([-0.015, -0.005, 0.005, 0.015])
    windows = [[list(1.0 + spread), list(1.0 - g + 0.5 * spread)] for g in gains]
    per_fold = -np.asarray(gains)
    assert per_fold.mean() + stats.t.ppf(0.975, 2) * per_fold.std(ddof=1) / np.sqrt(3) > 0  # not resolved
    assert choose_epoch(curves)[0] == 0
    e, rows = choose_epoch(curves, windows)
    d = np.subtract(rows[1]["score_phases"], rows[0]["score_phases"])
    assert len(d) == 12 and d.mean() + stats.t.ppf(0.975, 11) * d.std(ddof=1) / np.sqrt(12) < 0
    assert e == 1 and rows[1]["fold_scores"] == pytest.approx(curves[0][1:] + curves[1][1:] + curves[2][1:])
    assert rows[1]["score"] == pytest.approx(np.mean([np.mean(w[1]) for w in windows]))


def test_window_log_gains_resolve_a_gain_that_one_expensive_window_hides():
    """One fold, six windows whose epoch-0 costs differ 10x (1, 1.5, 2, 1, 1.2, 15), each 20 % cheaper after
    epoch 1 within +-2 %. Paired as costs over the fold's epoch-0 mean (the expensive window's difference is ten
    times the others'), the interval straddles 0; paired as ln(cost / the window's epoch-0 cost), the gain is
    resolved: both intervals as scipy's t gives them. The log gains do not change when a window's cost is scaled."""
    from scipy import stats

    def hw(d):
        return stats.t.ppf(0.975, d.size - 1) * d.std(ddof=1) / np.sqrt(d.size)

    level = np.array([1.0, 1.5, 2.0, 1.0, 1.2, 15.0])
    gain = np.array([0.80, 0.82, 0.78, 0.81, 0.79, 0.80])
    per_window = [list(level), list(level * gain)]
    by_mean = np.array(per_window) / level.mean()
    d = by_mean[1] - by_mean[0]
    assert d.mean() + hw(d) > 0  # the fold-mean scale hides the gain
    logs = window_log_ratios(per_window)
    assert logs[0] == [0.0] * 6 and logs[1] == pytest.approx(np.log(gain), abs=1e-15)
    dl = np.asarray(logs[1])
    assert dl.mean() + hw(dl) < 0
    curves = [[1.0, float(np.mean(level * gain) / np.mean(level))]]
    assert choose_epoch(curves, [by_mean.tolist()])[0] == 0
    e, rows = choose_epoch(curves, [logs])
    assert e == 1 and rows[1]["score"] == pytest.approx(np.mean(np.log(gain)))
    scaled = [list(np.array(w) * [1, 1, 1, 1, 1, 100.0]) for w in per_window]
    assert np.allclose(window_log_ratios(scaled), logs, rtol=0, atol=1e-14)
    assert window_log_ratios([[1.0, 2.0], [float("nan"), 0.0]])[1] == [float("inf")] * 2  # no gain to read


def test_fold_blocks_and_windows_do_not_overlap(tmp_path):
    """Each fold's validation windows lie in its block; no training window (nor its warm-up) touches the block;
    the blocks tile the training span."""
    log_path = tmp_path / "log.npz"
    synthetic_log(log_path, n=9000)
    cfg = data_config(log_path, folds=3)
    prep = LT.prepare(cfg, "all")
    k0, k1 = prep.train_span
    blocks = D.fold_bounds(k0, k1, 3)
    assert blocks[0][0] == k0 and blocks[-1][1] == k1 and all(b[1] == n[0] for b, n in zip(blocks, blocks[1:]))
    folds = LT.make_folds(prep, cfg, "all")
    L = prep.train.u.shape[-1] - int(prep.train.start[0])
    W = int(prep.train.start[0])
    for fold, (a, b) in zip(folds, blocks):
        vs, ts = fold.validation_windows.starts, fold.train_windows.starts
        assert np.all(vs >= a) and np.all(vs + L <= b)
        assert np.all((ts + L <= a) | (ts - W >= b)), (fold.index, ts)
        assert fold.train.u.shape[0] == ts.size and fold.validation.u.shape[0] == vs.size
    with pytest.raises(ConfigError, match="data.folds"):
        LT.make_folds(prep, data_config(log_path, folds=7), "all")


def test_bad_folds_anchors_correction_span_and_rest_counts_are_one_line_errors(tmp_path):
    for key, value in (("data.folds", "1"), ("data.folds", "-2"), ("data.anchors", "-1"),
                       ("data.correction_span", "-0.5"), ("data.correction_span", "inf"), ("data.rest_counts", "-1"),
                       ("data.rest_counts", "nan")):
        run_dir = tmp_path / f"{key}{value}"
        proc = scriptrun.run([sys.executable, str(ROOT / "scripts" / "train.py"), "data=emps", "region=all",
                              f"{key}={value}", f"hydra.run.dir={run_dir}"], cwd=ROOT,
                             env={**os.environ, "PYTHONWARNINGS": "ignore"}, timeout=120)
        err = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(err) == 1 and err[0].startswith(f"error: {key}"), proc.stderr
        assert not run_dir.exists()


def test_anchor_windows_cost_nothing_for_their_prior_and_something_for_another(tmp_path):
    """The anchors' force is the prior's: the untrained residual MBNN of that prior scores 0 on them, one with a
    Coulomb level 1 N higher does not; they reach 2 |v|max each way and a standstill."""
    import dataclasses

    from lugre_torch.learning.mbnn import LuGreMBNN, MBNNConfig
    from lugre_torch.learning.objective import cost

    synthetic_log(tmp_path / "log.npz")
    prep = LT.prepare(data_config(tmp_path / "log.npz"), "all")
    an = LT.anchor_records(prep, 1000, 100)
    f = prep.nominal.friction
    same = LuGreMBNN(MBNNConfig(), f, prep.log.dt, False)
    same.use_prior(f)
    other = LuGreMBNN(MBNNConfig(), f, prep.log.dt, False)
    other.use_prior(dataclasses.replace(f, Fc=f.Fc + 1.0, Fs=f.Fs + 1.0))
    with torch.no_grad():
        assert float(cost(same, prep.nominal, an)) < 1e-12
        assert float(cost(other, prep.nominal, an)) > 0.01
    vmax = float(np.max(np.abs(prep.log.v[slice(*prep.train_span)])))
    assert float(an.v_meas.max()) == pytest.approx(2 * vmax) and float(an.v_meas.min()) == pytest.approx(-2 * vmax)
    assert torch.all(an.v_meas[-1, -900:] == 0) and float(an.v_meas[-1, 0]) > 0  # stopped, then 0.9 s at rest
    assert torch.all(an.start == 1100 - 100)  # eq 25 counts the last 0.1 s


def test_correction_span_makes_the_friction_its_prior_past_twice_the_span():
    """A residual MBNN whose theta correction is a constant -0.3 of its scale: in steady sliding its friction grows
    from 23.7 N at |v|max to 57 N at 3 |v|max, which the physicality check refuses (growth > 2). With the correction
    span at |v|max: the same friction up to |v|max (bit for bit), and from 2 |v|max on exactly the prior's steady
    friction, its Coulomb level Fc (closed form: phi z_ss + sigma1 v = g(v) for the analytic coefficients)."""
    from lugre_torch.learning.mbnn import LuGreMBNN, MBNNConfig
    from lugre_torch.physics.params import LuGre

    dt, vmax, fc = 1e-3, 0.1, 20.0
    prior = LuGre(Fs=fc, Fc=fc, vs=1e-3, sigma0=1e5, sigma1=300.0, sigma2=0.0)
    model = LuGreMBNN(MBNNConfig(hidden=4), prior, dt, False)
    model.use_prior(prior)
    with torch.no_grad():
        model.theta_nn.output_layer.bias.fill_(-0.3)
    speeds = torch.tensor([0.05, 0.1, 0.2, 0.25, 0.3], dtype=torch.float64)
    steady = lambda: model(speeds[:, None].expand(-1, 2000).contiguous())[0][:, -1].detach()  # noqa: E731
    free = steady()
    loose = LT.friction_physicality(model, vmax, (0.0, 0.2), dt, fc)
    model.set_correction_span(vmax)
    held = steady()
    tight = LT.friction_physicality(model, vmax, (0.0, 0.2), dt, fc)
    assert float(free[-1]) > 2.2 * fc and loose["growth"] > 2 and loose["failed"] == ["growth"], loose
    assert torch.equal(held[:2], free[:2])
    np.testing.assert_allclose(held[2:].numpy(), fc, rtol=1e-12)
    assert tight["physical"] and tight["failed"] == [] and tight["growth"] < 1.2, tight
    assert tight["max_in_span_n"] == loose["max_in_span_n"]
    with pytest.raises(ConfigError, match="correction_span"):
        model.set_correction_span(-1.0)


def test_rest_speed_holds_the_bristle_state_at_rest():
    """A residual MBNN whose varphi correction is a constant -0.005: at rest varphi = 0.995, so after a stop the
    bristle state, and the friction with it, relaxes to zero (tau 0.2 s), which the physicality check refuses
    (standstill drift > 0.1 Fc). With a rest speed v_r: varphi is the analytic 1 at rest, so the friction holds
    its value at the stop exactly (eq 15 with v = 0: z(k) = z(k-1)), the check passes, and wherever |v| >= 2 v_r
    the coefficients are those of the model without it, bit for bit."""
    from lugre_torch.learning.mbnn import LuGreMBNN, MBNNConfig, previous
    from lugre_torch.physics.params import LuGre

    dt, vmax, fc, v_r = 1e-3, 0.1, 20.0, 5e-5
    prior = LuGre(Fs=fc, Fc=fc, vs=1e-3, sigma0=1e5, sigma1=300.0, sigma2=0.0)
    model = LuGreMBNN(MBNNConfig(hidden=4), prior, dt, False)
    model.use_prior(prior)
    with torch.no_grad():
        model.varphi_nn.output_layer.bias.fill_(-0.005 / float(model.varphi_nn.out_scale))
    up = 0.02 * np.sin(np.linspace(0.0, np.pi / 2, 300)) ** 2
    v = torch.tensor(np.concatenate([up, np.full(300, 0.02), up[::-1], np.zeros(2000)]), dtype=torch.float64)
    moving = v.abs() >= 2 * v_r
    with torch.no_grad():
        free, coefs_free = model(v[None])[0][0], model._coefficients(v, previous(v))
        loose = LT.friction_physicality(model, vmax, (0.0, 0.2), dt, fc)
        model.set_rest_speed(v_r)
        held, coefs_held = model(v[None])[0][0], model._coefficients(v, previous(v))
    tight = LT.friction_physicality(model, vmax, (0.0, 0.2), dt, fc)
    rest = held[900:]
    assert loose["failed"] == ["standstill_drift_n"], loose
    assert abs(float(free[-1])) < 0.01 * abs(float(free[900])) and abs(float(held[900])) > 1.0
    assert float(rest.max() - rest.min()) <= 1e-12 * float(rest.abs().max())  # held (to the scan's rounding)
    assert all(torch.equal(a[moving], b[moving]) for a, b in zip(coefs_held, coefs_free))
    assert not torch.equal(coefs_held[1], coefs_free[1]) and torch.all(coefs_held[1][(v == 0) & (previous(v) == 0)] == 1.0)
    assert tight["physical"] and tight["standstill_drift_n"] == 0.0, tight
    with pytest.raises(ConfigError, match="rest_speed"):
        model.set_rest_speed(-1.0)


@pytest.mark.slow
def test_friction_stays_physical_beyond_the_record_and_the_check_can_fail(tmp_path):
    """A model trained on the synthetic log with the anchors (data.anchors=1) is physical up to 3 |v|max and over
    10 s at rest (finite, no jump through zero, |F| growing at most 2x past the span, no drift at rest); the same
    check refuses a model whose bristle recurrence is unstable (varphi > 1) and a sign(v) law."""
    from lugre_torch.learning.fit import TrainConfig, fit
    from lugre_torch.learning.mbnn import LuGreMBNN, MBNNConfig
    from lugre_torch.learning.records import RegionConfig

    log = tmp_path / "log.npz"
    synthetic_log(log)
    cfg_d = data_config(log, anchors=1)
    prep = LT.prepare(cfg_d, "all")
    cfg = TrainConfig(model=MBNNConfig(hidden=4, identify_plant=False), region=RegionConfig.preset("all", max_epochs=3),
                      data=cfg_d, threads=1, tensorboard=False)
    cfg = LT.training_config(cfg, prep)
    torch.set_num_threads(1)
    r = fit(cfg, None, None, None, progress=False, records=(LT.with_anchors(prep.train, prep, 1), prep.validation))
    k0, k1 = prep.train_span
    vmax = float(np.max(np.abs(prep.log.v[k0:k1])))
    stroke = (float(prep.log.q[k0:k1].min()), float(prep.log.q[k0:k1].max()))
    good = LT.friction_physicality(r.model, vmax, stroke, prep.log.dt, prep.reference.Fc)
    assert good["physical"], good
    bad = LuGreMBNN(MBNNConfig(hidden=4), prep.nominal.friction, prep.log.dt, False)
    bad.use_prior(prep.nominal.friction)
    with torch.no_grad():
        bad.varphi_nn.output_layer.bias.fill_(0.01)  # varphi = 1.01 at rest: z grows 1 % a sample
    worse = LT.friction_physicality(bad, vmax, stroke, prep.log.dt, prep.reference.Fc)
    assert not worse["physical"] and "standstill_drift_n" in worse["failed"], worse

    class Sign(torch.nn.Module):
        def forward(self, v, x_meas=None):
            return 20.0 * torch.sign(v), v

    jump = LT.friction_physicality(Sign(), vmax, stroke, prep.log.dt, 20.0)
    assert jump["max_step_n"] >= 39.0 and not jump["physical"] and "max_step_n" in jump["failed"]
