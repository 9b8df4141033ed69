"""Recorded logs (``learning.data``, ``learning.reference``, ``physics.record_loop``) against independent references.

References: the EMPS benchmark's published reference model and its README's controller (the recorded
vir), a simulated log whose plant is known (a round trip through the file path), scipy's solve_ivp on
the rigid body, finite differences of the closed-loop objective, and the one-line errors on bad input
as a user types them.
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import scriptrun
import torch
from scipy.integrate import solve_ivp

from lugre_torch.errors import ConfigError
from lugre_torch.learning import data as D
from lugre_torch.learning.reference import identify_coulomb_viscous
from lugre_torch.physics.record_loop import RecordPlant, run_record_loop

ROOT = Path(__file__).resolve().parents[1]
EMPS = ROOT.parent / "shared" / "data" / "emps" / "DATA_EMPS.mat"
needs_emps = pytest.mark.skipif(not EMPS.is_file(), reason="../shared/data/emps/DATA_EMPS.mat is not beside the clone")
# the benchmark's published reference model (its README): M kg, Fv N s/m, Fc N, offset N
PUBLISHED = {"M": 95.1089, "Fv": 203.5034, "Fc": 20.3935, "offset": -3.1648}


def emps_config(**kw) -> D.DataConfig:
    """configs/data/emps.yaml as the schema (the test reads the yaml, so the config file is what is tested)."""
    from omegaconf import OmegaConf

    cfg = OmegaConf.merge(OmegaConf.structured(D.DataConfig), OmegaConf.load(ROOT / "configs" / "data" / "emps.yaml"),
                          kw)
    return OmegaConf.to_object(cfg)


@pytest.fixture(scope="module")
def emps():
    return D.load_log(emps_config())


@needs_emps
def test_coulomb_viscous_reproduces_the_published_reference_model(emps):
    """Item 3: on the whole record, M, Fv, Fc within 1 % of the published values, the offset within 0.1 N,
    and the relative force error near the published ~4.1 % (measured: 4.19 %)."""
    assert emps.dt == pytest.approx(1e-3, rel=1e-6) and emps.n == 24841
    ref, err = identify_coulomb_viscous(emps.q, emps.force, emps.dt)
    for key in ("M", "Fv", "Fc"):
        assert getattr(ref, key) == pytest.approx(PUBLISHED[key], rel=0.01), key
    assert abs(ref.offset - PUBLISHED["offset"]) < 0.1
    assert 3.9 < err < 4.5


@needs_emps
def test_emps_force_units_and_the_controller_formula_reproduce_vir(emps):
    """gtau * vir is the force (35.15 N/V); the README's controller on the recorded qm, qg reproduces the recorded
    vir to ~0.004 V rms, and the loop's controller (record_loop) computes the same vir from the same positions."""
    g = emps.gains
    assert emps.drive_gain == pytest.approx(35.15, abs=0.01) and (g["kp"], g["kv"]) == (160.18, 243.45)
    np.testing.assert_allclose(emps.force, emps.drive_gain * emps.drive, rtol=1e-15)
    q, qg = emps.q, emps.reference
    dq = (q[2:] - q[:-2]) / (2 * emps.dt)
    vir = np.clip(g["kv"] * (g["kp"] * (qg[2:] - q[2:]) - dq), -10, 10)
    assert np.sqrt(np.mean((vir - emps.drive[2:]) ** 2)) < 0.01
    # the loop with an infinitely heavy plant (J huge: it does not move from its measured state in 3 samples)
    plant = RecordPlant(J=1e12, B=1e-6, offset=0.0, kp=g["kp"], kv=g["kv"], gain=emps.drive_gain, saturation=10.0,
                        dt=emps.dt)
    k0 = 5000
    f64 = lambda x: torch.as_tensor(x, dtype=torch.float64)  # noqa: E731
    res = run_record_loop(plant, f64(qg[None, k0:k0 + 1]), f64(q[None, k0 - 2:k0 + 1]), f64([0.0]),
                          lambda v, vp, s, q: (torch.zeros_like(v), s))
    assert float(res.force[0, 0]) == pytest.approx(emps.drive_gain * vir[k0 - 2], rel=1e-12)


@needs_emps
def test_emps_regions_are_located(emps):
    """DATA_EMPS: 7 velocity sign changes (one in the last 20 %), no start from standstill (no stop > ~8 ms)."""
    rule = D.WindowRule()
    rev = D.reversal_indices(emps.v, rule.v_reverse)
    assert len(rev) == 7
    assert int(np.sum(rev >= D.split_index(emps, emps_config()))) == 1
    for k in rev:  # each is a sign change of the velocity
        assert np.sign(emps.v[k]) != np.sign(emps.v[k - 1])
    assert D.start_indices(emps.v, emps.dt, rule.v_still, rule.still_s).size == 0
    with pytest.raises(ConfigError, match=r"^region.name: .*start from standstill"):
        D.window_starts(emps, "start", 0, emps.n, 1000, rule)


def test_zero_phase_velocity_of_a_sine_has_no_lag():
    """filtfilt + central differences: a 2 Hz sine's derivative, exact in phase and amplitude (to 1e-4)."""
    dt = 1e-3
    t = np.arange(0, 4, dt)
    q = 0.01 * np.sin(2 * np.pi * 2 * t)
    v, a = D.zero_phase_velocity(q, dt, 100.0)
    inner = slice(200, -200)
    w = 2 * np.pi * 2
    np.testing.assert_allclose(v[inner], 0.01 * w * np.cos(w * t[inner]), atol=1e-4 * 0.01 * w)
    np.testing.assert_allclose(a[inner], -0.01 * w * w * np.sin(w * t[inner]), atol=1e-3 * 0.01 * w * w)


def test_record_loop_plant_is_the_exact_rigid_body():
    """The loop's plant step against solve_ivp (tight tolerances) on J dv/dt = u - B v - offset - F, u and F held."""
    plant = RecordPlant(J=95.0, B=200.0, offset=-3.0, kp=160.0, kv=243.0, gain=35.0, saturation=10.0, dt=1e-3)
    N = 60
    t = np.arange(N) * plant.dt
    qg = 0.002 * np.sin(2 * np.pi * 3 * t)
    fric = lambda v, vp, s, q: (20.0 * torch.tanh(v / 1e-3), s)  # noqa: E731 - a smooth Coulomb-like friction
    res = run_record_loop(plant, torch.as_tensor(qg[None]), torch.zeros(1, 3, dtype=torch.float64),
                          torch.zeros(1, dtype=torch.float64), fric)
    q, v = 0.0, 0.0
    for k in range(N - 1):
        assert res.q[0, k].item() == pytest.approx(q, abs=1e-11) and res.v[0, k].item() == pytest.approx(v, abs=1e-10)
        u, F = res.force[0, k].item(), res.friction[0, k].item()
        sol = solve_ivp(lambda _, y: [y[1], (u - plant.B * y[1] - plant.offset - F) / plant.J], (0, plant.dt),
                        [res.q[0, k].item(), res.v[0, k].item()], rtol=1e-12, atol=1e-15)
        q, v = sol.y[0, -1], sol.y[1, -1]


def test_record_loop_passes_each_sample_position_to_the_friction():
    """A friction of position alone, F = A sin(2 pi q / p) (a force ripple), in the loop: against an independent
    re-run (the controller's formula in plain Python, each sample's rigid body by solve_ivp with u and F held),
    the loop's q, v, force and friction agree; F[k] is the ripple at the loop's own q[k] (the measured q[k0] at
    the start, the simulated position after), and without the ripple the trajectory differs (the position matters)."""
    A, pitch = 15.0, 0.004
    plant = RecordPlant(J=95.0, B=200.0, offset=-3.0, kp=160.0, kv=243.0, gain=35.0, saturation=10.0, dt=1e-3)
    N = 80
    t = np.arange(N) * plant.dt
    q_init = np.array([0.0100, 0.0101, 0.0102])  # q[k0-2], q[k0-1], q[k0], m
    v0 = 0.1
    qg = q_init[2] + v0 * t + 0.003 * np.sin(2 * np.pi * 4 * t)
    ripple = lambda q: A * np.sin(2 * np.pi * q / pitch)  # noqa: E731
    f64 = lambda x: torch.as_tensor(np.asarray(x, dtype=float), dtype=torch.float64)  # noqa: E731
    res = run_record_loop(plant, f64(qg[None]), f64(q_init[None]), f64([v0]),
                          lambda v, vp, s, q: (A * torch.sin(2 * np.pi * q / pitch), s))
    qs, v = list(q_init), v0
    for k in range(N):
        q = qs[-1]
        vir = min(10.0, max(-10.0, plant.kv * (plant.kp * (qg[k] - q) - (q - qs[-3]) / (2 * plant.dt))))
        u, F = plant.gain * vir, ripple(q)
        assert res.q[0, k].item() == pytest.approx(q, abs=1e-12) and res.v[0, k].item() == pytest.approx(v, abs=1e-10)
        assert res.force[0, k].item() == pytest.approx(u, abs=1e-6) and res.friction[0, k].item() == pytest.approx(F, abs=1e-9)
        sol = solve_ivp(lambda _, y: [y[1], (u - plant.B * y[1] - plant.offset - F) / plant.J], (0, plant.dt),
                        [q, v], rtol=1e-12, atol=1e-15)
        qs.append(sol.y[0, -1])
        v = sol.y[1, -1]
    assert res.friction[0, 0].item() == pytest.approx(ripple(q_init[2]), rel=1e-12)
    flat = run_record_loop(plant, f64(qg[None]), f64(q_init[None]), f64([v0]), lambda v, vp, s, q: (0.0 * v, s))
    assert float((flat.q - res.q).abs().max()) > 1e-7


@pytest.mark.parametrize("inputs", [[], ["direction", "ripple", "position"]])
def test_closed_loop_objective_gradient_matches_finite_differences(emps_or_synthetic, inputs):
    """autograd through the re-run loop (and the MBNN in it) equals central differences of the cost; with
    position inputs (model.inputs) the model reads the loop's own q[k], so the gradient also runs through the
    simulated position."""
    from lugre_torch.learning.closed_loop import closed_loop_cost, loop_windows
    from lugre_torch.learning.mbnn import LuGreMBNN, MBNNConfig
    from lugre_torch.physics.params import LuGre

    log = emps_or_synthetic
    w = loop_windows(log, np.array([3000, 9000]), 40, 0.02)
    lugre = LuGre(Fs=20.0, Fc=20.0, vs=1e-3, sigma0=2e6, sigma1=2.8e4)
    torch.manual_seed(0)
    cfg = MBNNConfig(hidden=2, input_lead=0.0, inputs=inputs, pitch=0.01, x_scale=0.25,
                     net_inputs=["direction", "position"])
    model = LuGreMBNN(cfg, lugre, log.dt, False)
    model.use_prior(lugre)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.01 * torch.randn_like(p))
    plant = RecordPlant(95.0, 203.0, -3.0, 160.18, 243.45, 35.15, 10.0, log.dt)
    params = list(model.parameters())
    loss = closed_loop_cost(model, plant, w)
    # a re-run that left the drive's range (a model pushing the axis harder than the 351 N saturation) is inf/NaN
    assert math.isfinite(loss.item())
    # the score's compiled step (physics.loop.MBNNStep) re-runs the same loop to rounding
    assert closed_loop_cost(model, plant, w, compiled=True).item() == pytest.approx(loss.item(), rel=1e-10)
    grads = torch.autograd.grad(loss, params)
    for p, g in zip(params, grads):
        flat = p.data.view(-1)
        for i in range(min(2, flat.numel())):
            # the cost rounds at ~1e-12 relative (phi z + sigma1 v: two ~4 kN terms over 40 steps; measured),
            # so a step of 1e-6 differences that noise (0.7 % off); at 1e-4 the truncation is below 1e-4
            h = 1e-4
            old = flat[i].item()
            with torch.no_grad():
                flat[i] = old + h
                up = closed_loop_cost(model, plant, w).item()
                flat[i] = old - h
                down = closed_loop_cost(model, plant, w).item()
                flat[i] = old
            fd = (up - down) / (2 * h)
            assert g.view(-1)[i].item() == pytest.approx(fd, rel=1e-4, abs=1e-9 * max(1.0, abs(loss.item())))


@pytest.fixture(scope="module")
def emps_or_synthetic(tmp_path_factory):
    """The EMPS log, or a synthetic closed-loop log with its variables where the file is absent."""
    if EMPS.is_file():
        return D.load_log(emps_config())
    path = tmp_path_factory.mktemp("log") / "log.npz"
    _synthetic_log(path)
    return D.load_log(_synthetic_config(path))


def _synthetic_log(path: Path, n: int = 12000, dt: float = 1e-3, ripple: float = 0.0, **override) -> None:
    """A closed-loop log of the record loop itself (J 95 kg, Coulomb 20 N, plus ``ripple`` N sin(2 pi q / 2.5 mm)),
    saved like EMPS's variables.

    Its kinematics are EMPS's: a 0.254 m stroke with a 6.24 s period (peak speed 0.128 m/s, EMPS's
    largest; at samples 3000 and 9000, where the gradient test's windows start, 0.016 and 0.046 m/s,
    EMPS's there being 0.042)."""
    t = np.arange(n) * dt
    qg = 0.127 * (1 - np.cos(2 * np.pi * t / 6.24))
    plant = RecordPlant(95.0, 200.0, -3.0, 160.18, 243.45, 35.15, 10.0, dt)
    res = run_record_loop(plant, torch.as_tensor(qg[None]), torch.zeros(1, 3, dtype=torch.float64),
                          torch.zeros(1, dtype=torch.float64),
                          lambda v, vp, s, q: (20.0 * torch.tanh(v / 1e-3) + ripple * torch.sin(2 * np.pi * q / 2.5e-3), s))
    arrays = {"t": t, "qm": res.q[0].numpy(), "qg": qg, "vir": res.force[0].numpy() / 35.15, "gtau": 35.15,
              "kp": 160.18, "kv": 243.45, **override}
    np.savez(path, **arrays)


def _synthetic_config(path: Path, **kw) -> D.DataConfig:
    return emps_config(path=str(path), **kw)


def test_simulated_log_round_trip_recovers_the_plant(tmp_path):
    """trajectory.npz of scripts/simulate.py, loaded as a file (position x, force u, the zero-phase velocity),
    through the real-data path (to_records) into identify_lugre: the simulated plant's J, B, Fc, sigma0 and
    sigma1 come back (measured: within 0.2 %, 0.2 %, 0.05 %, 0.06 %, 1.5 %). The true plant has Fs = Fc (no
    Stribeck switch for the learner to model); the one window starts at rest, where z = 0 is exact."""
    from lugre_torch.learning.identify import identify_lugre
    from lugre_torch.physics.params import Stage, drifted_table1

    out = tmp_path / "sim"
    true = drifted_table1()
    proc = scriptrun.run([sys.executable, str(ROOT / "scripts" / "simulate.py"), "command.duration=2.5", "plot=false",
                          f"plant.true.friction.Fs={true.friction.Fc}", f"hydra.run.dir={out}"], cwd=ROOT,
                         timeout=300, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert proc.returncode == 0, proc.stderr
    cfg = D.DataConfig(kind="file", path=str(out / "trajectory.npz"), time="t", position="x", force="u",
                       controller=D.RecordController(kind="none"), velocity_estimate="zero_phase",
                       velocity_cutoff_hz=100.0, segment_s=2.49, warmup_s=0.0)
    log = D.load_log(cfg)
    assert log.dt == pytest.approx(5e-4)
    L = D.window_length(log, cfg, log.n)
    starts = D.window_starts(log, "all", 0, log.n, L, D.WindowRule())
    rec = D.to_records(log, starts, L, offset=0.0)
    # the records carry the log's position (model.inputs 'ripple', 'position'): the file's x over each window
    np.testing.assert_array_equal(rec.x_meas.numpy(), np.load(out / "trajectory.npz")["x"][starts[:, None] + np.arange(L)])
    found, report = identify_lugre(Stage(), rec, log.dt, False, identify_plant=True, iters=30)
    assert found.J == pytest.approx(true.J, rel=0.01)
    assert found.B == pytest.approx(true.B, rel=0.01)
    assert found.friction.Fc == pytest.approx(true.friction.Fc, rel=0.01)
    assert found.friction.sigma0 == pytest.approx(true.friction.sigma0, rel=0.02)
    assert found.friction.sigma1 == pytest.approx(true.friction.sigma1, rel=0.05)


def test_csv_and_npz_load_the_same_log(tmp_path):
    """A .csv with a header row and a .npz of the same columns give the same SI log (mm converted to m)."""
    t = np.arange(500) * 1e-3
    x_mm = 5 * np.sin(2 * np.pi * t)
    f = np.cos(2 * np.pi * t)
    np.savez(tmp_path / "a.npz", time=t, x=x_mm / 1e3, F=f)
    (tmp_path / "a.csv").write_text("time,x,F\n" + "\n".join(f"{a:.17g},{b:.17g},{c:.17g}" for a, b, c in zip(t, x_mm, f)))
    common = dict(kind="file", time="time", force="F", controller=D.RecordController(kind="none"))
    a = D.load_log(D.DataConfig(path=str(tmp_path / "a.npz"), position="x", **common))
    b = D.load_log(D.DataConfig(path=str(tmp_path / "a.csv"), position="x", position_unit="mm", **common))
    np.testing.assert_allclose(a.q, b.q, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(a.force, b.force)


# --- bad input, as a user types it -------------------------------------------------------------------------------
def run_train(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    return scriptrun.run([sys.executable, str(ROOT / "scripts" / "train.py"), *args], cwd=ROOT, env=env,
                         timeout=300)


def assert_one_line_error(proc, field: str, run_dir: Path, *words: str) -> None:
    err = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr
    assert len(err) == 1 and err[0].startswith(f"error: {field}"), proc.stderr
    for w in words:
        assert w in err[0], err[0]
    assert "Traceback" not in proc.stderr + proc.stdout
    assert not run_dir.exists(), list(run_dir.rglob("*"))


def _bad_files(tmp: Path) -> dict:
    n = 3000
    t = np.arange(n) * 1e-3
    files = {}
    for name, override in {"ok": {}, "short_var": {"vir": np.zeros(n - 5)}, "nan": {"qm": np.where(t > 1, np.nan, t * 0.01)},
                           "nonuniform": {"t": t * (1 + 0.2 * (t > 1.5))}, "decreasing": {"t": t[::-1].copy()}}.items():
        path = tmp / f"{name}.npz"
        _synthetic_log(path, n=n, **override)
        files[name] = path
    return files


@pytest.mark.slow
def test_train_on_a_log_bad_input(tmp_path):
    """Each bad log gives one line naming the field and the file, exit 2, no run directory."""
    files = _bad_files(tmp_path)
    cases = [
        (["data.path=/nonexistent/x.mat"], "data.path", ("no such file",)),
        (["data.drive=volts"], "data.drive", ("no variable 'volts'",)),
        ([f"data.path={files['short_var']}"], "data.drive", ("short_var.npz", "as long as")),
        ([f"data.path={files['nan']}"], "data.position", ("nan.npz", "NaN")),
        ([f"data.path={files['nonuniform']}"], "data.time", ("nonuniform.npz", "uniform")),
        ([f"data.path={files['decreasing']}"], "data.time", ("increasing",)),
        ([f"data.path={files['ok']}", "data.segment_s=100"], "data.segment_s", ("ok.npz",)),
        (["data.heldout_fraction=1.5"], "data.heldout_fraction", ("(0, 1)",)),
        (["region=start"], "region.name", ("start from standstill",)),
        (["objective=closed_loop"], "optim", ("adam",)),
        (["data=simulated"], "region.name", ("recorded log",)),  # region=all needs a log
        (["data.model_candidates=[{hiden: 3}]"], "data.model_candidates[0]", ("unknown: 'hiden'",)),
        (["data.model_candidates=[{inputs: [speed]}]"], "data.model_candidates[0].inputs", ("speed",)),
        (["resume=true"], "resume", ("model_candidates",)),
    ]
    for i, (args, field, words) in enumerate(cases):
        out = tmp_path / f"run_{i}"  # not the field: a name with [] is no Hydra override value
        if not EMPS.is_file() and not args[0].startswith(("data.path", "data=")):
            continue  # the case needs the EMPS record itself
        base = ["region=all"] + ([] if args[0].startswith("data=") else ["data=emps"])
        proc = run_train(*base, *args, f"hydra.run.dir={out}")
        assert_one_line_error(proc, field, out, *words)


def test_data_config_rejects_bad_values():
    for kw, field in ((dict(heldout_fraction=0.0), "data.heldout_fraction"), (dict(segment_s=-1.0), "data.segment_s"),
                      (dict(velocity_estimate="kalman"), "data.velocity_estimate"), (dict(split="half"), "data.split"),
                      (dict(position_unit="inch"), "data.position_unit"), (dict(path="log.txt"), "data.path"),
                      (dict(max_memory_gb=0.0), "data.max_memory_gb"),
                      (dict(drive="", force="F", disturbance="d", disturbance_in_drive=True), "data.disturbance_in_drive")):
        with pytest.raises(ConfigError, match=rf"^{field}:"):
            emps_config(**kw).validate()
    assert math.isclose(emps_config().heldout_fraction, 0.2)


def test_known_disturbance_is_added_to_the_drive_force_and_to_the_rerun(tmp_path):
    """data.disturbance: the applied force is gain * drive + scale * d, and the re-run adds scale * d to the
    controller's output (a constant 2-unit disturbance at 5 N per unit moves the simulated force by 10 N at k0)."""
    from lugre_torch.learning.closed_loop import loop_windows

    path = tmp_path / "log.npz"
    _synthetic_log(path, n=2000, d=np.full(2000, 2.0))
    plain = D.load_log(_synthetic_config(path))
    dist = D.load_log(_synthetic_config(path, disturbance="d", disturbance_scale=5.0))
    np.testing.assert_allclose(dist.force, plain.force + 10.0, rtol=0, atol=1e-12)
    plant = RecordPlant(95.0, 200.0, -3.0, 160.18, 243.45, 35.15, 10.0, plain.dt)
    fric = lambda v, vp, s, q: (torch.zeros_like(v), s)  # noqa: E731
    w0, w1 = (loop_windows(log, np.array([500]), 5, 0.0) for log in (plain, dist))
    r0 = run_record_loop(plant, w0.reference, w0.q_init, w0.v0, fric, None, w0.disturbance)
    r1 = run_record_loop(plant, w1.reference, w1.q_init, w1.v0, fric, None, w1.disturbance)
    assert float(r1.force[0, 0] - r0.force[0, 0]) == pytest.approx(10.0, abs=1e-9)


@pytest.mark.slow
def test_evaluate_accepts_a_position_input_checkpoint(tmp_path):
    """scripts/train.py then scripts/evaluate.py on a log with model.inputs [direction, ripple, position] (the
    synthetic log given a force ripple of 3 N at a 2.5 mm pitch): both run; the mbnn row's inverse force error
    is the checkpoint's model driven by the measured velocity and the encoder position (recomputed here), and
    its simulation is the record re-run in a plain loop here (the controller's formula, the rigid body under
    ZOH, the model's step reading the loop's own position)."""
    from lugre_torch.learning.checkpoint import load_checkpoint, model_from_checkpoint
    from lugre_torch.learning.closed_loop import mbnn_friction

    path = tmp_path / "log.npz"
    _synthetic_log(path, ripple=3.0)
    train, ev = tmp_path / "train", tmp_path / "eval"
    proc = run_train("data=emps", f"data.path={path}", "region=all", "region.max_epochs=2", "model.hidden=2",
                     "model.hidden_additive=4", "tensorboard=false", "patience=0", "model.pitch=0.0025",
                     "model.inputs=[direction,ripple,position]", "model.x_scale=0.25", "data.model_candidates=[]",
                     f"hydra.run.dir={train}")
    assert proc.returncode == 0, proc.stderr
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "evaluate.py"), f"checkpoint={train / 'checkpoint.pt'}",
                           "data=emps", f"data.path={path}", "plots=false", f"hydra.run.dir={ev}"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    import json

    m = json.loads((ev / "evaluation.json").read_text())["models"]["mbnn"]
    ck = load_checkpoint(train / "checkpoint.pt")
    model = model_from_checkpoint(ck)
    assert model.cfg.needs_position and model.a_nn is not None
    log = D.load_log(_synthetic_config(path))
    k0 = D.split_index(log, _synthetic_config(path))
    J, B, off = ck["nominal_plant"]["J"], ck["nominal_plant"]["B"], ck["log"]["offset"]
    f64 = lambda x: torch.as_tensor(x, dtype=torch.float64)  # noqa: E731
    with torch.no_grad():
        F = model(f64(log.v), x_meas=f64(log.q))[0].numpy()
    rel = lambda y_hat, y: 100 * np.linalg.norm(y - y_hat) / np.linalg.norm(y)  # noqa: E731
    s = slice(k0, log.n)
    assert m["inverse_force_error_pct"] == pytest.approx(rel(J * log.a[s] + B * log.v[s] + off + F[s], log.force[s]),
                                                         rel=1e-9)
    # the re-run: the model's state at k0 from its warm-up over the measured record (0.2 s), then a plain loop
    g, dt, lead = log.gains, log.dt, model.cfg.input_lead
    W = 200
    with torch.no_grad():
        _, (z, vin_prev) = mbnn_friction(model, f64(log.v[None, k0 - W:k0]), f64(log.v[None, k0]),
                                         f64(log.q[None, k0 - W:k0]), f64(log.q[None, k0]))
    e = math.exp(-B * dt / J)
    x, v, v_prev, u_sim = [log.q[k0 - 2], log.q[k0 - 1], log.q[k0]], log.v[k0], log.v[k0], []
    for k in range(k0, log.n):
        vir = min(10.0, max(-10.0, g["kv"] * (g["kp"] * (log.reference[k] - x[-1]) - (x[-1] - x[-3]) / (2 * dt))))
        u = log.drive_gain * vir
        vin = v + lead * (v - v_prev)
        with torch.no_grad():
            Fk, z = model.step(f64([vin]), vin_prev, z, f64([x[-1]]))
        vin_prev, Fk = f64([vin]), float(Fk[0])
        u_sim.append(u)
        w = (u - off - Fk) / B
        x, v_prev, v = [x[-2], x[-1], x[-1] + w * dt + (v - w) * (1 - e) * J / B], v, e * v + (1 - e) * w
    assert m["sim_force_error_pct"] == pytest.approx(rel(np.array(u_sim), log.force[s]), rel=1e-6)
