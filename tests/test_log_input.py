"""Logs read the way they were recorded (``learning.data``, ``experiments.evaluate``): the disturbance in or
beside the drive, the benchmark's IDIM force error, a user's CSV by overrides alone (``data=log``), the
one-line errors on degenerate logs, and the docs citing files that exist.

References: synthetic closed-loop logs of the record loop whose applied force is known, a sinusoidal motion
whose IDIM error has a closed form, the EMPS benchmark's published reference model, scipy's own filters.
"""
from __future__ import annotations

import hashlib
import io
import json
import math
import os
import re
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

import scriptrun
from lugre_torch.errors import ConfigError
from lugre_torch.experiments.evaluate import IdimConfig, idim_force_error_pct, idim_samples
from lugre_torch.learning import data as D
from lugre_torch.learning.closed_loop import loop_windows
from lugre_torch.physics.record_loop import RecordPlant, run_record_loop

ROOT = Path(__file__).resolve().parents[1]
EMPS = ROOT.parent / "shared" / "data" / "emps" / "DATA_EMPS.mat"
needs_emps = pytest.mark.skipif(not EMPS.is_file(), reason="../shared/data/emps/DATA_EMPS.mat is not beside the clone")
PUBLISHED = {"M": 95.1089, "Fv": 203.5034, "Fc": 20.3935, "offset": -3.1648}  # the benchmark README's, SI
GAIN, KP, KV = 35.15, 160.18, 243.45
PLANT = RecordPlant(95.0, 200.0, -3.0, KP, KV, GAIN, 10.0, 1e-3)  # the synthetic logs' axis (SI)
ENV = {**os.environ, "PYTHONWARNINGS": "ignore"}
TINY = ["region.max_epochs=1", "model.hidden=2", "tensorboard=false", "patience=0"]


def config(path: Path, over: dict | None = None, name: str = "emps") -> D.DataConfig:
    """configs/data/<name>.yaml over the schema, with ``over`` on top (as Hydra composes data=<name> data.*=...)."""
    from omegaconf import OmegaConf

    cfg = OmegaConf.merge(OmegaConf.structured(D.DataConfig),
                          OmegaConf.load(ROOT / "configs" / "data" / f"{name}.yaml"), {"path": str(path), **(over or {})})
    return OmegaConf.to_object(cfg)


def closed_loop_log(n: int = 6000, disturbance: np.ndarray | None = None) -> dict:
    """The record loop of PLANT (friction 20 tanh(v / 1 mm/s) N) on EMPS-like strokes, with an optional known
    disturbance d (N) added to the controller's output: its q, qg, the controller's output vir (V) and the applied
    force u = GAIN vir + d (N)."""
    t = np.arange(n) * PLANT.dt
    qg = 0.127 * (1 - np.cos(2 * np.pi * t / 6.24))
    d = np.zeros(n) if disturbance is None else disturbance
    f64 = lambda x: torch.as_tensor(x, dtype=torch.float64)  # noqa: E731
    res = run_record_loop(PLANT, f64(qg[None]), torch.zeros(1, 3, dtype=torch.float64),
                          torch.zeros(1, dtype=torch.float64), lambda v, vp, s, q: (20.0 * torch.tanh(v / 1e-3), s),
                          None, f64(d[None]))
    u = res.force[0].numpy()
    return {"t": t, "qm": res.q[0].numpy(), "qg": qg, "vir": (u - d) / GAIN, "u": u, "d": d}


def pulses(n: int, dt: float = 1e-3, height: float = 40.0) -> np.ndarray:
    """A pulse train of ``height`` N: 50 ms on, every 0.4 s, alternating in sign."""
    t = np.arange(n) * dt
    k = np.floor(t / 0.4)
    return np.where((t - 0.4 * k) < 0.05, height * np.where(k % 2 == 0, 1.0, -1.0), 0.0)


# --- data.disturbance_in_drive -------------------------------------------------------------------------------
def test_disturbance_in_drive_tells_and_reads_both_kinds_of_log(tmp_path):
    """Two logs of one closed-loop run with a known 40 N pulse train: one records the controller's output as its
    drive (the disturbance beside it), the other the drive the axis got (the controller's output + d / gain, the
    benchmark's test record's kind). drive_disturbance_share says which (0 and 1); with the matching
    data.disturbance_in_drive both load the applied force the loop applied, and the re-run (its own controller on the
    recorded positions, plus the known d) reproduces that force sample by sample; the wrong setting is off by d."""
    n = 3000
    rec = closed_loop_log(n, pulses(n))
    kinds = {False: rec["vir"], True: rec["u"] / GAIN}  # disturbance_in_drive -> the recorded drive
    for in_drive, vir in kinds.items():
        path = tmp_path / f"in_drive_{in_drive}.npz"
        np.savez(path, t=rec["t"], qm=rec["qm"], qg=rec["qg"], vir=vir, d=rec["d"], gtau=GAIN, kp=KP, kv=KV)
        log = D.load_log(config(path, {"disturbance": "d", "disturbance_in_drive": in_drive}))
        np.testing.assert_allclose(log.force, rec["u"], rtol=0, atol=1e-9)
        np.testing.assert_array_equal(log.disturbance, rec["d"])  # still the models' known input
        assert D.drive_disturbance_share(log) == pytest.approx(float(in_drive), abs=1e-9)
        # the re-run's force at every sample: one-sample windows from the measured state at each k >= 2
        k = np.arange(2, n)
        w = loop_windows(log, k, 1, 0.0)
        sim = run_record_loop(PLANT, w.reference, w.q_init, w.v0, lambda v, vp, s, q: (0.0 * v, s), None, w.disturbance)
        np.testing.assert_allclose(sim.force[:, 0].numpy(), log.force[k], rtol=0, atol=1e-9)
        wrong = D.load_log(config(path, {"disturbance": "d", "disturbance_in_drive": not in_drive}))
        np.testing.assert_allclose(wrong.force - log.force, (1.0 if in_drive else -1.0) * rec["d"], atol=1e-9)
    with pytest.raises(ConfigError, match=r"^data.disturbance: .*disturbance_in_drive=true"):
        config(tmp_path / "x.npz", {"disturbance_in_drive": True}).validate()


# --- idim_force_error_pct ------------------------------------------------------------------------------------
def test_idim_error_has_its_closed_form_on_a_sinusoidal_motion():
    """q = A sin(w t) at 2 Hz; the force is the model's M a + Fv v + offset plus an error E cos(2 pi 7 t) and a
    230 Hz component N sin(2 pi 230 t), which decimation by 10 (1 kHz -> 100 Hz) must filter out before it keeps
    every 10th sample. Over whole periods the decimated signals' norms are their RMS values, each component scaled
    by the anti-alias filter's gain g(f) = |H(f)|^2 (forward and back; H: scipy.signal.decimate's order-8
    Chebyshev I, evaluated here by sosfreqz), so the IDIM error is
    100 E g7 / sqrt 2 / sqrt((offset g0)^2 + ((M A w^2)^2 + (Fv A w)^2) g2^2 / 2 + (E g7)^2 / 2) (measured: within
    3e-5). Kept every 10th sample without the anti-alias filter, the 230 Hz component would alias to 30 Hz and
    the error would be ~5x that."""
    from scipy.signal import cheby1, sosfreqz

    dt, M, Fv, off, A, E, N = 1e-3, 95.0, 200.0, -3.0, 0.01, 5.0, 25.0
    w = 2 * np.pi * 2.0
    t = np.arange(4200) * dt  # 4 s scored after 10 decimated samples (0.1 s) at each end: 8 and 28 periods
    q = A * np.sin(w * t)
    force = M * (-A * w * w * np.sin(w * t)) + Fv * A * w * np.cos(w * t) + off + E * np.cos(2 * np.pi * 7 * t) \
        + N * np.sin(2 * np.pi * 230 * t)
    idim = IdimConfig()
    v, a = D.zero_phase_velocity(q, dt, idim.cutoff_hz, idim.order)
    f_hat = M * a + Fv * v + off
    got = idim_force_error_pct(force, f_hat, 0, t.size, idim)
    sos = cheby1(8, 0.05, 0.8 / idim.decimation, output="sos")
    g = lambda f: abs(sosfreqz(sos, worN=[f], fs=1 / dt)[1][0]) ** 2  # noqa: E731
    expect = 100 * (E * g(7) / math.sqrt(2)) / math.sqrt((off * g(0)) ** 2 + ((M * A * w * w) ** 2 + (Fv * A * w) ** 2)
                                                          * g(2) ** 2 / 2 + (E * g(7)) ** 2 / 2)
    assert got == pytest.approx(expect, rel=1e-3)
    kept = idim_samples(t.size, 0, t.size, idim)
    assert (kept[0], kept[-1], kept.size) == (10, 409, 400)
    naive = 100 * np.linalg.norm((force - f_hat)[100:4100:10]) / np.linalg.norm(force[100:4100:10])
    assert naive > 4 * expect
    # a span inside the record: the decimated samples from its first sample on, the filters run through its ends
    inner = idim_force_error_pct(force, f_hat, 1000, 3000, idim)
    assert inner == pytest.approx(rel(decimate_(f_hat)[100:300], decimate_(force)[100:300]), rel=1e-12)


def rel(y_hat, y):
    return 100 * np.linalg.norm(y - y_hat) / np.linalg.norm(y)


def decimate_(x):
    from scipy.signal import decimate

    return decimate(x, 10)


@needs_emps
def test_idim_error_of_the_reference_model_on_the_whole_emps_record():
    """The benchmark's published reference model on the whole of DATA_EMPS, its force error formed the IDIM way
    (the README: ~4.1 %; measured 4.035 %), and evaluate's computation equals scipy's filters applied here."""
    from scipy.io import loadmat
    from scipy.signal import butter, decimate, filtfilt

    d = loadmat(str(EMPS))
    q, force = d["qm"].ravel(), float(d["gtau"].item()) * d["vir"].ravel()
    b, a = butter(4, 100.0, fs=1e3)
    v = np.gradient(filtfilt(b, a, q), 1e-3)
    acc = np.gradient(v, 1e-3)
    P = PUBLISHED
    f_hat = P["M"] * acc + P["Fv"] * v + P["Fc"] * np.sign(v) + P["offset"]
    expect = rel(decimate(f_hat, 10)[10:-10], decimate(force, 10)[10:-10])
    log = D.load_log(config(EMPS))
    v_i, a_i = D.zero_phase_velocity(log.q, log.dt, 100.0, 4)
    got = idim_force_error_pct(log.force, P["M"] * a_i + P["Fv"] * v_i + P["Fc"] * np.sign(v_i) + P["offset"], 2,
                               log.n, IdimConfig())
    assert got == pytest.approx(expect, rel=1e-9)
    assert 3.9 < got < 4.2


# --- data=log: a user's CSV by overrides ---------------------------------------------------------------------
def documented_example() -> list[str]:
    """The overrides of the example in configs/data/log.yaml's header (the lines the docs show)."""
    text = (ROOT / "configs" / "data" / "log.yaml").read_text()
    lines = re.search(r"#\s+python scripts/train.py (.*?)\n(?!#\s+ ?data\.)", text, re.S).group(1)
    words = " ".join(x.lstrip("# ").rstrip("\\ ") for x in lines.splitlines()).split()
    return words


def write_csv(path: Path, rec: dict, rows: slice = slice(None)) -> None:
    """The example's columns: t in ms, x and x_ref in mm, the drive u in V."""
    cols = [rec["t"][rows] * 1e3, rec["qm"][rows] * 1e3, rec["qg"][rows] * 1e3, rec["vir"][rows]]
    path.write_text("t,x,x_ref,u\n" + "\n".join(",".join(f"{c:.17g}" for c in row) for row in zip(*cols)) + "\n")


def run(script: str, *args: str):
    return scriptrun.run([sys.executable, str(ROOT / "scripts" / script), *args], cwd=ROOT, env=ENV, timeout=600)


from test_data import assert_one_line_error  # noqa: E402  (one helper for the one-line-error contract)


@pytest.fixture(scope="module")
def csv_run(tmp_path_factory):
    """The documented data=log example trained (tiny) on a synthetic CSV: (its run dir, the CSV, the record)."""
    tmp = tmp_path_factory.mktemp("csv")
    rec = closed_loop_log(8000)
    path = tmp / "my.csv"
    write_csv(path, rec)
    example = [w.replace("my.csv", str(path)) for w in documented_example()]
    out = tmp / "train"
    proc = run("train.py", *example, *TINY, f"hydra.run.dir={out}")
    assert proc.returncode == 0, proc.stderr
    return out, path, rec, example


@pytest.mark.slow
def test_a_csv_trains_and_evaluates_with_overrides_alone(csv_run, tmp_path):
    """configs/data/log.yaml's example (ms, mm, V with a numeric gain) trains and evaluates a synthetic CSV of a
    95 kg axis: the log read is the record in SI (the same arrays as its .npz in m and s), the identified mass is
    the axis's (a unit slip would move it by 10^3 or more), and evaluate.py reports every metric."""
    out, path, rec, example = csv_run
    assert example[:3] == ["data=log", "region=all", f"data.path={path}"]
    from omegaconf import OmegaConf

    over = OmegaConf.from_dotlist([x.removeprefix("data.") for x in example[2:]])  # as Hydra applies data.*=...
    log = D.load_log(config(path, OmegaConf.to_container(over), name="log"))
    np.testing.assert_allclose(log.q, rec["qm"], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(log.force, GAIN * rec["vir"], rtol=1e-12)
    assert log.dt == pytest.approx(1e-3, rel=1e-12)
    m = json.loads((out / "metrics.json").read_text())
    assert m["data"] == "log" and m["log"]["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert m["log"]["J"] == pytest.approx(PLANT.J, rel=0.03) and m["log"]["dt"] == pytest.approx(1e-3)
    ev = tmp_path / "eval"
    proc = run("evaluate.py", f"checkpoint={out / 'checkpoint.pt'}", *example[:1], *example[2:], "plots=false",
               f"hydra.run.dir={ev}")
    assert proc.returncode == 0, proc.stderr
    models = json.loads((ev / "evaluation.json").read_text())["models"]
    assert sorted(models) == ["coulomb_viscous", "lugre", "mbnn"]
    for row in models.values():
        assert all(math.isfinite(x) and x > 0 for x in row.values()) and "idim_force_error_pct" in row


@pytest.mark.slow
def test_degenerate_logs_get_one_line_naming_the_field(tmp_path):
    """Each degenerate log (train.py data=emps data.path=...): exit 2, one line naming the field, no run directory."""
    n = 8000
    t = np.arange(n) * 1e-3
    scalars = {"gtau": GAIN, "kp": KP, "kv": KV}
    ok = closed_loop_log(n)  # reverses at 3.12 s, inside the training span (the first 6.4 s)
    files = {"short": {"t": t[:10], "qm": ok["qm"][:10], "qg": ok["qg"][:10], "vir": ok["vir"][:10]},
             "constant": {"t": t, "qm": np.full(n, 0.01), "qg": np.full(n, 0.01), "vir": np.full(n, 0.3)},
             "one_way": {"t": t, "qm": 0.05 * t, "qg": 0.05 * t, "vir": 1.0 + 0.01 * np.sin(t)},
             "ok": {k: ok[k] for k in ("t", "qm", "qg", "vir")}}
    for name, arrays in files.items():
        np.savez(tmp_path / f"{name}.npz", **arrays, **scalars)
    header = io.BytesIO()  # a .npz whose members claim 1e11 samples each (and hold none)
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (10 ** 11,)})
    with zipfile.ZipFile(tmp_path / "huge.npz", "w") as z:
        for key in ("t", "qm", "qg", "vir"):
            z.writestr(f"{key}.npy", header.getvalue())
    f = lambda name: f"data.path={tmp_path / name}.npz"  # noqa: E731
    cases = [
        ([f("short")], "data.time", ("at least 16 samples", "short.npz")),
        ([f("constant")], "data.position", ("constant", "constant.npz")),
        ([f("one_way")], "data.position", ("both ways", "one_way.npz")),
        ([f("huge")], "data.path", ("memory budget", "1e+11 samples")),
        ([f("ok"), "data.max_memory_gb=0.001"], "data.path", ("memory budget", "0.001 GiB")),
        ([f("ok"), "data.segment_s=7"], "data.segment_s", ("records 0-7.999 s (8 s, 8000 samples)",
                                                            "span is 0-6.399 s (6.4 s", "segment_s = 7 s")),
        ([f("ok"), "data.segment_s=1.5"], "data.segment_s", ("training part is 0-5.119 s (5.12 s",
                                                              "validation part 5.12-6.399 s (1.28 s",
                                                              "windows of 1.5 s", "after 0.1 s of warm-up")),
        ([f("ok"), "data.disturbance_in_drive=true"], "data.disturbance", ("disturbance_in_drive=true",)),
        ([f("ok"), "data.velocity_cutoff_hz=600"], "data.velocity_cutoff_hz", ("Nyquist", "500 Hz")),
        ([f("ok"), "data.controller.kind=none"], "data.controller.kind", ("closed loop",)),
    ]
    for i, (args, field, words) in enumerate(cases):
        out = tmp_path / f"run_{i}"
        proc = run("train.py", "data=emps", "region=all", "data.model_candidates=[]", *TINY, *args,
                   f"hydra.run.dir={out}")
        assert_one_line_error(proc, field, out, *words)
    out = tmp_path / "no_path"
    assert_one_line_error(run("train.py", "data=log", "region=all", f"hydra.run.dir={out}"), "data.path", out,
                          "a file path")


@pytest.mark.slow
def test_evaluate_refuses_degenerate_logs_and_idim_settings(csv_run, tmp_path):
    """evaluate.py on the CSV run's checkpoint: a 10-row CSV, a constant position (a ZeroDivisionError once), a
    held-out span too short for the IDIM's filters, IDIM settings out of range: one line each, no run directory."""
    out, path, rec, example = csv_run
    short, const = tmp_path / "short.csv", tmp_path / "const.csv"
    write_csv(short, rec, slice(0, 10))
    write_csv(const, {**rec, "qm": np.full(rec["t"].size, 0.01)})
    data = [w for w in example if not w.startswith(("data.path=", "region="))]
    cases = [([f"data.path={short}"], "data.time", ("at least 16 samples", "short.csv")),
             ([f"data.path={const}"], "data.position", ("constant",)),
             ([f"data.path={path}", "data.heldout_fraction=0.005"], "data.heldout_fraction",
              ("0 decimated samples", "7.96-7.999 s (0.04 s, 40 samples)")),
             ([f"data.path={path}", "idim.cutoff_hz=600"], "idim.cutoff_hz", ("Nyquist", "500 Hz")),
             ([f"data.path={path}", "idim.decimation=1"], "idim.decimation", (">= 2",))]
    for i, (args, field, words) in enumerate(cases):
        ev = tmp_path / f"eval_{i}"
        proc = run("evaluate.py", f"checkpoint={out / 'checkpoint.pt'}", *data, *args, "plots=false",
                   f"hydra.run.dir={ev}")
        assert_one_line_error(proc, field, ev, *words)


# --- the docs cite files that exist ----------------------------------------------------------------------------
CITED = re.compile(r"(?<![\w./-])((?:\.\./shared/|configs/|lugre_torch/|tests/|scripts/|docs/|examples/|\.ci/)"
                   r"[\w./-]*[\w/])")


def test_docs_cite_only_files_that_exist():
    """Every repository path README.md and docs/*.md cite (configs/..., lugre_torch/..., tests/...::name, ...)
    exists, and a cited test function is defined in its file (../shared/ paths: where that folder is beside)."""
    missing = []
    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for i, line in enumerate(doc.read_text().splitlines(), 1):
            for m in CITED.finditer(line):
                rel = m.group(1)
                if rel.startswith("../shared/") and not (ROOT.parent / "shared").is_dir():
                    continue
                if not (ROOT / rel).exists():
                    missing.append(f"{doc.name}:{i}: {rel}")
            for m in re.finditer(r"(tests/\w+\.py)::(\w+)", line):
                if (ROOT / m.group(1)).is_file() and not re.search(rf"def {m.group(2)}\w*\(",
                                                                   (ROOT / m.group(1)).read_text()):
                    missing.append(f"{doc.name}:{i}: {m.group(0)}")
    assert not missing, missing


def test_memory_budget_counts_the_folds_trained_at_once(tmp_path):
    """data.folds = K trains K folds in lockstep, (K - 1) trainings over the span's windows at once: a log whose
    samples x (8 B x columns + LOG_BYTES_PER_SAMPLE) fit the budget loads with data.folds=0, and with data.folds=3
    (twice the training bytes) it is refused before it is read, one line naming data.path and data.folds."""
    n = 8000
    log = closed_loop_log(n)
    path = tmp_path / "log.npz"
    np.savez(path, **{k: log[k] for k in ("t", "qm", "qg", "vir")}, gtau=GAIN, kp=KP, kv=KV)
    one = n * (8 * 7 + D.LOG_BYTES_PER_SAMPLE) / 2 ** 30  # 7 variables, the longest n samples
    two = n * (8 * 7 + 2 * D.LOG_BYTES_PER_SAMPLE) / 2 ** 30
    budget = 0.5 * (one + two)
    assert D.load_log(config(path, {"max_memory_gb": budget, "folds": 0})).q.size == n
    with pytest.raises(ConfigError) as err:
        D.load_log(config(path, {"max_memory_gb": budget, "folds": 3}))
    msg = str(err.value)
    assert msg.startswith("data.path:") and "3 folds' trainings held at once" in msg and "data.folds" in msg
    assert "\n" not in msg
