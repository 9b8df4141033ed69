"""scripts/train.py on a log and scripts/evaluate.py, end to end as a user runs them (subprocesses).

The coulomb_viscous row of evaluation.json is checked against an independent re-computation here:
numpy least squares on the training span, and the record's controller (the data README's formula)
around the rigid body in a plain Python loop.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import scriptrun
import torch
from omegaconf import OmegaConf
from scipy.io import loadmat
from scipy.signal import butter, decimate, filtfilt

ROOT = Path(__file__).resolve().parents[1]
EMPS = ROOT.parent / "shared" / "data" / "emps" / "DATA_EMPS.mat"
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not EMPS.is_file(), reason="../shared/data/emps/DATA_EMPS.mat is not beside the clone")]
TINY = ["region.max_epochs=1", "model.hidden=2", "tensorboard=false", "patience=0"]
METRICS = ("inverse_force_error_pct", "idim_force_error_pct", "sim_force_error_pct", "sim_velocity_error_pct",
           "sim_position_rmse_mm")


def run(script: str, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    return scriptrun.run([sys.executable, str(ROOT / "scripts" / script), *args], cwd=ROOT, env=env,
                         timeout=600)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("emps") / "train"
    # data.folds=0: the single validation part's rule, checked below (the folds' rule: tests/test_folds.py)
    proc = run("train.py", "data=emps", "region=all", "data.folds=0", *TINY, f"hydra.run.dir={out}")
    assert proc.returncode == 0, proc.stderr
    return out


def test_train_on_emps_writes_the_log_metrics(trained):
    for name in ("checkpoint.pt", "metrics.json", "cost.png", "windows.png", "friction_heldout.png"):
        assert (trained / name).is_file(), name
    m = json.loads((trained / "metrics.json").read_text())
    assert m["data"] == "emps" and m["region"] == "all" and m["epochs"] == 1
    log = m["log"]
    assert log["sha256"] == hashlib.sha256(EMPS.read_bytes()).hexdigest()
    assert log["dt"] == pytest.approx(1e-3, rel=1e-6)
    assert 85 < log["J"] < 105 and 150 < log["B"] < 250 and -5 < log["offset"] < -1  # near the published M, Fv, offset
    ck = torch.load(trained / "checkpoint.pt", weights_only=True)  # plain data, the log's values too (issue 23)
    assert ck["data"]["kind"] == "file" and ck["dt"] == pytest.approx(1e-3, rel=1e-6)
    assert ck["log"]["offset"] == log["offset"]
    # the selection rule: the epoch of the lowest closed-loop validation cost is the result, and the cost the
    # metrics recompute with the saved weights is that epoch's
    scores = ck["history"]["select"]
    assert len(scores) == m["epochs"] + 1
    assert log["selected_epoch"] == ck["history"]["selected_epoch"] == int(np.argmin(scores))
    assert log["validation_closed_loop_cost"] == pytest.approx(min(scores), rel=1e-10)
    # data.model_candidates (configs/data/emps.yaml's list): the run's model is the lowest-cost candidate's
    sel = log["model_selection"]
    costs = [c["validation_closed_loop_cost"] for c in sel["candidates"]]
    listed = OmegaConf.load(ROOT / "configs" / "data" / "emps.yaml").model_candidates
    assert len(costs) == len(listed) >= 2 and sel["chosen"] == int(np.argmin(costs))
    assert log["validation_closed_loop_cost"] == pytest.approx(min(costs), rel=1e-10)
    assert ck["model"]["inputs"] == sel["candidates"][sel["chosen"]]["model"].get("inputs", [])


def _reference_rows(split: float = 0.8):
    """coulomb_viscous on the held-out span, recomputed independently of lugre_torch."""
    d = loadmat(str(EMPS))
    q, qg, vir = (d[k].ravel() for k in ("qm", "qg", "vir"))
    gtau, kp, kv = (float(d[k].item()) for k in ("gtau", "kp", "kv"))
    dt, n = 1e-3, q.size
    force = gtau * vir
    k1 = int(round(n * split))
    b, a = butter(4, 100.0, fs=1 / dt)
    qf = filtfilt(b, a, q)
    v = np.gradient(qf, dt)
    acc = np.gradient(v, dt)
    qt = filtfilt(b, a, q[:k1])
    vt = np.gradient(qt, dt)
    at = np.gradient(vt, dt)
    keep = slice(10, k1 - 10, 10)
    X = np.stack([at, vt, np.sign(vt), np.ones(k1)], 1)[keep]
    M, Fv, Fc, off = np.linalg.lstsq(X, force[:k1][keep], rcond=None)[0]
    rel = lambda y_hat, y: 100 * np.linalg.norm(y - y_hat) / np.linalg.norm(y)  # noqa: E731
    s = slice(k1, n)
    inv = rel(M * acc[s] + Fv * v[s] + Fc * np.sign(v[s]) + off, force[s])
    # the benchmark's IDIM: the same inverse model and the force decimated by 10 over the whole record (scipy's
    # anti-alias filter), scored on the decimated samples of the span, the record's last 10 of them left out
    dec = np.arange(0, n, 10)
    keep = (dec >= k1) & (np.arange(dec.size) < dec.size - 10)
    idim = rel(decimate(M * acc + Fv * v + Fc * np.sign(v) + off, 10)[keep], decimate(force, 10)[keep])
    # the record's loop: vir[k] = kv (kp (qg[k] - q[k]) - (q[k] - q[k-2]) / (2 dt)), the rigid body under ZOH
    e = math.exp(-Fv * dt / M)
    x = [q[k1 - 2], q[k1 - 1], q[k1]]
    vel = v[k1]
    F_sim, v_sim, q_sim = [], [], []
    for k in range(k1, n):
        u = gtau * min(10.0, max(-10.0, kv * (kp * (qg[k] - x[-1]) - (x[-1] - x[-3]) / (2 * dt))))
        F_sim.append(u), v_sim.append(vel), q_sim.append(x[-1])
        w = (u - off - Fc * np.sign(vel)) / Fv
        x = [x[-2], x[-1], x[-1] + w * dt + (vel - w) * (1 - e) * M / Fv]
        vel = e * vel + (1 - e) * w
    return {"inverse_force_error_pct": inv, "idim_force_error_pct": idim, "sim_force_error_pct": rel(np.array(F_sim), force[s]),
            "sim_velocity_error_pct": rel(np.array(v_sim), v[s]),
            "sim_position_rmse_mm": 1e3 * float(np.sqrt(np.mean((np.array(q_sim) - q[s]) ** 2)))}


def test_evaluate_scores_the_held_out_span(trained, tmp_path):
    out = tmp_path / "eval"
    proc = run("evaluate.py", f"checkpoint={trained / 'checkpoint.pt'}", "data=emps", f"hydra.run.dir={out}")
    assert proc.returncode == 0, proc.stderr
    ev = json.loads((out / "evaluation.json").read_text())
    assert Path(ev["record"]) == EMPS.resolve()
    assert ev["sha256"] == hashlib.sha256(EMPS.read_bytes()).hexdigest()
    t = loadmat(str(EMPS))["t"].ravel()
    k1 = int(round(t.size * 0.8))
    assert ev["span_s"] == pytest.approx([k1 * 1e-3, (t.size - 1) * 1e-3], abs=1e-9)  # the last 20 %
    assert sorted(ev["models"]) == ["coulomb_viscous", "lugre", "mbnn"]
    for m in ev["models"].values():
        assert sorted(m) == sorted(METRICS) and all(math.isfinite(x) and x > 0 for x in m.values())
    expect = _reference_rows()
    for key in METRICS:
        assert ev["models"]["coulomb_viscous"][key] == pytest.approx(expect[key], rel=1e-6), key
    assert 3.9 < ev["models"]["coulomb_viscous"]["idim_force_error_pct"] < 4.3  # measured 4.124 % (4.909 at 1 kHz)
    assert ev["idim"] == {"order": 4, "cutoff_hz": 100.0, "decimation": 10, "edge": 10, "samples": 487,
                          "span_s": pytest.approx([19.88, 24.74], abs=1e-9)}
    md = (out / "evaluation.md").read_text()
    assert "| coulomb_viscous |" in md and "| mbnn |" in md
    for name in ("simulation.png", "friction_map.png"):
        assert (out / name).stat().st_size > 1000


def test_evaluate_bad_input(trained, tmp_path):
    """A checkpoint of another data kind or region, a bad held-out fraction, a missing file: one line, exit 2."""
    sim = tmp_path / "sim"
    proc = run("train.py", "region=start", "region.n_train=1", "region.n_heldout=1", "region.duration=0.2",
               "region.max_epochs=1", "model.hidden=2", "tensorboard=false", f"hydra.run.dir={sim}")
    assert proc.returncode == 0, proc.stderr
    cases = [([f"checkpoint={sim / 'checkpoint.pt'}"], "checkpoint", "data kind 'simulated'"),
             ([f"checkpoint={trained / 'checkpoint.pt'}", "data.heldout_fraction=0"], "data.heldout_fraction", "(0, 1)"),
             ([f"checkpoint={trained / 'checkpoint.pt'}", "data.path=/no/such.mat"], "data.path", "no such file"),
             (["checkpoint=/no/checkpoint.pt"], "checkpoint", "no such file")]
    for i, (args, field, words) in enumerate(cases):
        out = tmp_path / f"bad{i}"
        proc = run("evaluate.py", *args, f"hydra.run.dir={out}")
        err = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(err) == 1 and err[0].startswith(f"error: {field}"), proc.stderr
        assert words in err[0] and "Traceback" not in proc.stderr
        assert not out.exists()


def _state_blend(v: np.ndarray, dt: float, v_exit: float, v_still: float, rearm: float, ramp: float) -> np.ndarray:
    """The state blend's weight as evaluate.py's docstring states it, written out again here: r = 0 until |v| >=
    v_exit, then (time since) / ramp up to 1; back to 0 after |v| < v_still for rearm seconds."""
    r = np.zeros(v.size)
    on, since, still = False, 0.0, 0.0
    for k in range(v.size):
        s = abs(v[k])
        if not on and s >= v_exit:
            on, since, still = True, 0.0, 0.0
        elif on:
            still = still + dt if s < v_still else 0.0
            if still >= rearm:
                on, still = False, 0.0
        if on:
            r[k] = min(1.0, since / ramp)
            since += dt
    return r


def test_blend_weights_follow_the_state_blend_and_resume_from_their_state():
    """evaluate's state blend (physics.loop.state_blend_step, the closed loop's rule) against ``_state_blend`` on a
    start, a run, a standstill past the re-arm time and a second start; blended_friction resumed from the state
    after sample k0 - 1 (networks of constant force 0 and 1, so the blend's output is r) gives the rest of r."""
    from lugre_torch.experiments.evaluate import LogBlend, blend_weights, blended_friction

    dt = 1e-3
    v = np.concatenate([np.linspace(0, 0.02, 100), np.full(300, 0.02), np.linspace(0.02, 0, 50), np.zeros(700),
                        -np.linspace(0, 0.02, 100), np.full(200, -0.02)])
    blend = LogBlend(standstill_velocity=1e-4, rearm_time=0.5, blend_time=0.2)
    r, states = blend_weights(v, dt, blend, 0.01)
    ref = _state_blend(v, dt, 0.01, 1e-4, 0.5, 0.2)
    np.testing.assert_allclose(r, ref, rtol=0, atol=1e-12)
    assert (r == 1).any() and (r[960:1150] == 0).all() and r[-1] == 1  # ramped, re-armed, ramped again
    for k0 in (1, 420, 1200):
        zero = lambda vk, vp, s, q: (torch.zeros(1, dtype=torch.float64), s)  # noqa: E731
        one = lambda vk, vp, s, q: (torch.ones(1, dtype=torch.float64), s)  # noqa: E731
        fric, state = blended_friction(zero, None, one, None, states[k0 - 1], dt, blend, 0.01)
        got = []
        for k in range(k0, v.size):
            f, state = fric(torch.tensor([v[k]]), torch.tensor([v[k - 1]]), state, None)
            got.append(float(f[0]))
        np.testing.assert_allclose(got, r[k0:], rtol=0, atol=1e-12)


def test_evaluate_blends_the_reversal_network_by_the_motion_state(trained, tmp_path):
    """reverse_checkpoint adds 'mbnn_blend': never switched on it is the checkpoint alone; with the default blend its
    inverse force error is the state blend of both networks' friction, recomputed here from the two checkpoints."""
    from lugre_torch import load_model
    from lugre_torch.learning.data import DataConfig, load_log
    from omegaconf import OmegaConf

    # a reversal network of the same log: the trained one's checkpoint as region=reverse with its prior's Fs and
    # Fc 30 % higher (the blend's arithmetic does not depend on how it was trained; a training would cost ~20 s)
    rev = tmp_path / "rev"
    rev.mkdir()
    ck = torch.load(trained / "checkpoint.pt", weights_only=True)
    from lugre_torch.physics import layout as L

    prior = ck["state_dict"]["prior"].clone()  # the kernel's prior layout (the MBNN's 'prior' buffer)
    prior[[L.R_FS, L.R_FC]] *= 1.3
    torch.save({**ck, "region": "reverse", "state_dict": {**ck["state_dict"], "prior": prior}}, rev / "checkpoint.pt")
    args = [f"checkpoint={trained / 'checkpoint.pt'}", f"reverse_checkpoint={rev / 'checkpoint.pt'}", "data=emps",
            "plots=false"]
    never = tmp_path / "never"
    proc = run("evaluate.py", *args, "blend.exit_velocity=1000", f"hydra.run.dir={never}")
    assert proc.returncode == 0, proc.stderr
    models = json.loads((never / "evaluation.json").read_text())["models"]
    assert models["mbnn_blend"] == models["mbnn"]
    out = tmp_path / "blend"
    proc = run("evaluate.py", *args, "blend.exit_velocity=0.01", f"hydra.run.dir={out}")
    assert proc.returncode == 0, proc.stderr
    ev = json.loads((out / "evaluation.json").read_text())
    cfg = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(DataConfig),
                                              OmegaConf.load(ROOT / "configs" / "data" / "emps.yaml")))
    log = load_log(cfg)
    ck = torch.load(trained / "checkpoint.pt", weights_only=True)
    J, B, offset = ck["nominal_plant"]["J"], ck["nominal_plant"]["B"], ck["log"]["offset"]
    v, q = (torch.as_tensor(x, dtype=torch.float64) for x in (log.v, log.q))
    with torch.no_grad():
        F0 = load_model(trained / "checkpoint.pt")(v, x_meas=q)[0].numpy()
        F1 = load_model(rev / "checkpoint.pt")(v, x_meas=q)[0].numpy()
    r = _state_blend(log.v, log.dt, 0.01, 1e-4, 0.5, 0.2)
    assert 0 < r.mean() < 1 and (r == 1).any() and (r == 0).any()
    k0 = int(round(log.n * 0.8))
    s = slice(k0, log.n)
    f_hat = J * log.a[s] + B * log.v[s] + offset + ((1 - r) * F0 + r * F1)[s]
    expect = 100 * np.linalg.norm(f_hat - log.force[s]) / np.linalg.norm(log.force[s])
    assert ev["models"]["mbnn_blend"]["inverse_force_error_pct"] == pytest.approx(expect, rel=1e-9)
    assert ev["models"]["mbnn_blend"] != ev["models"]["mbnn"]
    for i, (extra, field) in enumerate([([f"reverse_checkpoint={trained / 'checkpoint.pt'}"], "reverse_checkpoint"),
                                        (["blend.blend_time=0"], "blend.blend_time")]):
        bad = tmp_path / f"bad{i}"
        proc = run("evaluate.py", *args, *extra, f"hydra.run.dir={bad}")
        err = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(err) == 1 and err[0].startswith(f"error: {field}"), proc.stderr
        assert not bad.exists()
