"""Checkpoints that never run code (issue 23): tensors and plain data only, loaded with weights_only=True.

A crafted ``.pt`` whose pickle would create a marker file when unpickled goes through every script that reads a
checkpoint (compensate, export, simulate, evaluate, convergence, train resume=true): each refuses it in one ``error: <argument>: ...`` line, exit 2, no traceback, and the marker is never
created (a control test shows that an unsafe load does create it). A checkpoint of the previous format (numpy
values pickled in it) is refused with the conversion command, which round-trips it. Every value read is
validated with the field named. The valid checkpoints are written by ``save_checkpoint`` from untrained networks
(no training: the tests take seconds).
"""
from __future__ import annotations

import copy
import math
import os
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

import scriptrun
import torch

from lugre_torch.errors import ConfigError
from lugre_torch.learning.checkpoint import (FORMAT, _plain, convert_checkpoint, load_checkpoint, load_model,
                                             model_from_checkpoint, save_checkpoint, validate_checkpoint)
from lugre_torch.learning.fit import TrainConfig, fit
from lugre_torch.learning.mbnn import LuGreMBNN, MBNNConfig
from lugre_torch.learning.optim import LevenbergMarquardt, OptimConfig
from lugre_torch.learning.records import RegionConfig

ROOT = Path(__file__).resolve().parents[1]


class Marker:
    """Unpickled, it creates (opens for writing) the file ``path``: the crafted payload."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)

    def __reduce__(self):
        return open, (self.path, "w")


def run(script: str, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    env.pop("HYDRA_FULL_ERROR", None)
    return scriptrun.run([sys.executable, str(ROOT / "scripts" / script), *args], cwd=ROOT, env=env, timeout=300)


def assert_refused(proc: subprocess.CompletedProcess, field: str, *words: str) -> str:
    """Exit 2, a single ``error: <field>: ...`` line on stderr, no traceback; the line."""
    err = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert len(err) == 1 and err[0].startswith(f"error: {field}: "), proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    for w in words:
        assert w in err[0], err[0]
    return err[0]


def history() -> dict:
    """A training history with the numpy values a run may hand over (save_checkpoint converts them)."""
    return {"cost": [np.float64(0.5), 0.25], "heldout_cost": np.array([0.75, 0.5]), "lr": [0.01, np.float32(0.02)],
            "grad_norm": (1.0, 2.0), "initial_cost": np.float64(1.0), "elapsed_s": np.float32(1.5),
            "init_report": {"identified": {"Fc": np.float64(14.0), "Fs": 22.0},
                            "identified_plant": {"J": np.float64(5.5), "B": 120.0}}}


def make_checkpoint(path: Path, region: str, log: dict | None = None, **model) -> Path:
    """An untrained network saved as training saves it (its config as the dataclasses give it: tuples)."""
    cfg = TrainConfig(model=MBNNConfig(hidden=2, **model), region=RegionConfig.preset(region))
    torch.manual_seed(0)
    net = LuGreMBNN(cfg.model, cfg.plant.nominal.friction, cfg.plant.dt, cfg.region.stribeck)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_checkpoint(path, net, LevenbergMarquardt(net.parameters(), 1e-2), asdict(cfg), cfg, cfg.plant.nominal, 2,
                    history(), log)
    return path


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """A valid start, reverse and recorded-log (region all, data kind file) checkpoint, and a crafted one."""
    d = tmp_path_factory.mktemp("ck")
    make_checkpoint(d / "start.pt", "start")
    make_checkpoint(d / "reverse.pt", "reverse")
    make_checkpoint(d / "log.pt", "all", log={"offset": np.float64(-2.5), "path": "x.mat", "sha256": "ab" * 32,
                                               "dt": 5e-4, "train_span_s": (0.0, 1.0)})
    ck = torch.load(d / "log.pt", weights_only=True)
    ck["data"] = {"kind": "file", "name": "emps"}
    torch.save(ck, d / "log.pt")
    return d


@pytest.fixture
def crafted(tmp_path):
    """(a checkpoint-looking file whose unpickling creates ``marker``, marker)."""
    marker = tmp_path / "MARKER"
    path = tmp_path / "crafted" / "checkpoint.pt"
    path.parent.mkdir()
    torch.save({"format": FORMAT, "region": "start", "payload": Marker(marker)}, path)
    assert not marker.exists()
    return path, marker


def test_the_crafted_file_runs_code_when_loaded_unsafely(crafted):
    """The control: torch.load(weights_only=False) creates the marker, so 'not created' below means 'not run'."""
    path, marker = crafted
    torch.load(path, weights_only=False)
    assert marker.exists()


def test_a_checkpoint_is_plain_data_and_loads_with_weights_only(base):
    ck = torch.load(base / "start.pt", weights_only=True)  # raises if anything else is in it
    assert ck["format"] == FORMAT and ck["region"] == "start" and ck["epoch"] == 2
    h = ck["history"]
    assert h["cost"] == [0.5, 0.25] and h["heldout_cost"] == [0.75, 0.5] and h["grad_norm"] == [1.0, 2.0]
    assert type(h["elapsed_s"]) is float and type(h["init_report"]["identified"]["Fc"]) is float
    assert ck["config"]["region"]["amplitude_mm_s"] == [25.0, 40.0]  # a tuple in RegionConfig
    assert ck["optimizer"] == {"lam": 0.01} and type(ck["optimizer"]["lam"]) is float
    assert all(type(t) is torch.Tensor for t in ck["state_dict"].values())
    log = torch.load(base / "log.pt", weights_only=True)["log"]
    assert type(log["offset"]) is float and log["train_span_s"] == [0.0, 1.0]
    net = load_model(base / "start.pt", "start_checkpoint")
    assert net.cfg.hidden == 2 and net.stribeck


@pytest.mark.parametrize("fields", ("R_SPAN", "R_REST"))
def test_a_checkpoint_saved_before_the_correction_span_or_rest_speed_loads_without_them(base, tmp_path, fields):
    """A residual network's prior of 9 fields (no correction span: physics.layout.PRIOR before R_SPAN) or 10 (no
    rest speed: before R_REST) loads with those 0, and the friction is that of the same weights with them zeroed."""
    from lugre_torch.physics import layout as L

    ck = torch.load(base / "start.pt", weights_only=True)
    new = load_model(base / "start.pt")
    assert ck["state_dict"]["prior"].numel() == L.N_PRIOR and new.correction_span == 0.0 == new.rest_speed
    ck["state_dict"]["prior"] = ck["state_dict"]["prior"][:getattr(L, fields)].clone()
    torch.save(ck, tmp_path / "old.pt")
    old = load_model(tmp_path / "old.pt")
    assert old.correction_span == 0.0 == old.rest_speed and old.prior.numel() == L.N_PRIOR
    v = torch.linspace(-0.05, 0.05, 300, dtype=torch.float64)
    with torch.no_grad():
        assert torch.equal(old(v)[0], new(v)[0])
    ck["state_dict"]["prior"] = ck["state_dict"]["prior"][:5].clone()  # any other length is refused, named
    torch.save(ck, tmp_path / "short.pt")
    with pytest.raises(ConfigError, match="checkpoint: weights do not match"):
        load_model(tmp_path / "short.pt")


def test_plain_converts_numpy_tuples_dataclasses_and_refuses_the_rest():
    out = _plain({"a": np.int64(3), "b": (np.bool_(True), np.float32(0.5)), "c": RegionConfig.preset("start"),
                  1: np.arange(2), "t": torch.nn.Parameter(torch.ones(2))})
    assert out["a"] == 3 and type(out["a"]) is int and out["b"] == [True, 0.5] and type(out["b"][0]) is bool
    assert out["c"]["name"] == "start" and out["c"]["amplitude_mm_s"] == [25.0, 40.0] and out[1] == [0, 1]
    assert type(out["t"]) is torch.Tensor and not out["t"].requires_grad
    for bad, where in (({"x": {"p": Path("/tmp")}}, "checkpoint.x.p"), ({"s": {1, 2}}, "checkpoint.s"),
                       ({"f": lambda: 0}, "checkpoint.f"), ({(1, 2): 0}, "checkpoint")):
        with pytest.raises(TypeError, match=f"^{where}: "):
            _plain(bad)


# --- the crafted file through every script that reads a checkpoint ---------------------------------------------

@pytest.mark.parametrize("script, args, field", [
    ("compensate.py", ["start_checkpoint={crafted}", "reverse_checkpoint={base}/reverse.pt"], "start_checkpoint"),
    ("compensate.py", ["start_checkpoint={base}/start.pt", "reverse_checkpoint={crafted}"], "reverse_checkpoint"),
    ("export.py", ["start_checkpoint={crafted}", "reverse_checkpoint={base}/reverse.pt"], "start_checkpoint"),
    ("export.py", ["start_checkpoint={base}/start.pt", "reverse_checkpoint={crafted}", "blend.default=state"],
     "reverse_checkpoint"),
    ("simulate.py", ["compensator=mbnn", "start_checkpoint={crafted}", "reverse_checkpoint={base}/reverse.pt",
                     "command.duration=0.2"], "start_checkpoint"),
    ("simulate.py", ["compensator=mbnn", "start_checkpoint={base}/start.pt", "reverse_checkpoint={crafted}",
                     "command.duration=0.2"], "reverse_checkpoint"),
    ("evaluate.py", ["checkpoint={crafted}", "data=emps", "data.path={tmp}/none.mat"], "checkpoint"),
    ("evaluate.py", ["checkpoint={base}/log.pt", "reverse_checkpoint={crafted}", "data=emps",
                     "data.path={tmp}/none.mat"], "reverse_checkpoint"),
    ("train.py", ["resume=true", "hydra.run.dir={crafted_dir}"], "resume"),
    ("convergence.py", ["start_checkpoint={crafted}", "reverse_checkpoint={base}/reverse.pt"], "start_checkpoint"),
    ("convergence.py", ["start_checkpoint={base}/start.pt", "reverse_checkpoint={crafted}"], "reverse_checkpoint"),
])
def test_every_script_refuses_a_file_that_would_run_code(base, crafted, tmp_path, script, args, field):
    path, marker = crafted
    fill = dict(crafted=path, base=base, tmp=tmp_path, crafted_dir=path.parent)
    args = [a.format(**fill) for a in args]
    if not any(a.startswith("hydra.run.dir=") for a in args):
        args.append(f"hydra.run.dir={tmp_path / 'out'}")
    if script == "export.py":
        pytest.importorskip("onnx")
    line = assert_refused(run(script, *args), field, "is refused: loading it would call io.open",
                          "nothing in it was run")
    assert "convert_checkpoint" not in line  # no advice to load it unsafely
    assert not marker.exists()
    assert not (tmp_path / "out").exists()
    assert sorted(p.name for p in path.parent.iterdir()) == ["checkpoint.pt"]  # resume: the directory as it was


def test_the_library_refuses_it_too(crafted):
    path, marker = crafted
    for call in (lambda: load_checkpoint(path, "start_checkpoint"), lambda: load_model(path, "start_checkpoint")):
        with pytest.raises(ConfigError, match="^start_checkpoint: .* is refused: loading it would call io.open"):
            call()
    assert not marker.exists()


# --- the previous format and its conversion ----------------------------------------------------------------------

def previous_format(src: Path, dst: Path) -> dict:
    """``src`` as the previous format wrote it: numpy scalars and arrays pickled in it; returns the plain dict."""
    ck = torch.load(src, weights_only=True)
    old = copy.deepcopy(ck)
    old["dt"] = np.float64(ck["dt"])
    old["nominal_plant"] = {k: np.float64(v) for k, v in ck["nominal_plant"].items()}
    old["history"]["cost"] = np.array(ck["history"]["cost"])
    old["history"]["elapsed_s"] = np.float32(ck["history"]["elapsed_s"])
    torch.save(old, dst)
    with pytest.raises(Exception):
        torch.load(dst, weights_only=True)
    return ck


def test_the_previous_format_is_refused_with_the_conversion_command(base, tmp_path):
    old = tmp_path / "old.pt"
    previous_format(base / "start.pt", old)
    line = assert_refused(run("compensate.py", f"start_checkpoint={old}", f"reverse_checkpoint={base / 'reverse.pt'}",
                              f"hydra.run.dir={tmp_path / 'out'}"), "start_checkpoint", "previous checkpoint format",
                          "numpy", f"python scripts/convert_checkpoint.py {old}")
    assert "if you trust the file" in line


def test_convert_round_trip(base, tmp_path):
    """convert_checkpoint.py PATH OUT writes the plain checkpoint (equal values, tensors bit for bit), PATH alone
    converts in place; both with the trust warning, atomically (no temporary file left)."""
    old = tmp_path / "old.pt"
    ck = previous_format(base / "start.pt", old)
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    script = str(ROOT / "scripts" / "convert_checkpoint.py")
    new = tmp_path / "new.pt"
    proc = scriptrun.run([sys.executable, script, str(old), str(new)], cwd=ROOT, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "only on files you trust" in proc.stderr and "weights_only=False" in proc.stderr
    back = torch.load(new, weights_only=True)
    assert back.keys() == ck.keys()
    for key in ck:
        if key != "state_dict":
            assert back[key] == ck[key], key
    assert back["history"]["elapsed_s"] == pytest.approx(1.5) and type(back["dt"]) is float
    assert all(torch.equal(back["state_dict"][k], v) for k, v in ck["state_dict"].items())
    load_model(new, "start_checkpoint")
    proc = scriptrun.run([sys.executable, script, str(old)], cwd=ROOT, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    load_checkpoint(old, "start_checkpoint")  # in place
    assert sorted(p.name for p in tmp_path.iterdir()) == ["new.pt", "old.pt"]
    # a converted file runs where the old one was refused
    ok = run("compensate.py", f"start_checkpoint={old}", f"reverse_checkpoint={tmp_path / 'none.pt'}",
             f"hydra.run.dir={tmp_path / 'out'}")
    assert_refused(ok, "reverse_checkpoint", "no such file")  # past the start checkpoint


def test_convert_refuses_a_file_with_other_globals_unloaded(crafted, tmp_path):
    path, marker = crafted
    before = path.read_bytes()
    proc = scriptrun.run([sys.executable, str(ROOT / "scripts" / "convert_checkpoint.py"), str(path)], cwd=ROOT,
                         env={**os.environ, "PYTHONWARNINGS": "ignore"}, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith("error: path: ")
    assert "io.open" in proc.stderr and not marker.exists() and path.read_bytes() == before
    with pytest.raises(ConfigError, match="^path: no such file"):
        convert_checkpoint(tmp_path / "none.pt")


# --- every value validated, the field named ----------------------------------------------------------------------

def _set(path: str, value):
    def mutate(ck):
        *head, last = path.split(".")
        d = ck
        for k in head:
            d = d[k]
        d[last] = value
    return mutate


def _del(path: str):
    def mutate(ck):
        *head, last = path.split(".")
        d = ck
        for k in head:
            d = d[k]
        del d[last]
    return mutate


def _weight(value):
    def mutate(ck):
        w = ck["state_dict"]["theta_nn.hidden_layer.weight"].clone()
        w[0, 0] = value
        ck["state_dict"]["theta_nn.hidden_layer.weight"] = w
    return mutate


CASES = [
    (_weight(math.nan), "state_dict.theta_nn.hidden_layer.weight: must be finite"),
    (_weight(math.inf), "state_dict.theta_nn.hidden_layer.weight: must be finite"),
    (_set("state_dict.prior", [1.0]), "state_dict.prior: must be a tensor"),
    (_set("dt", "abc"), "dt: must be a finite number > 0 s (got 'abc')"),
    (_set("dt", math.nan), "dt: must be a finite number > 0 s"),
    (_set("dt", True), "dt: must be a finite number > 0 s"),
    (_del("region"), "region: missing"),
    (_set("region", "sideways"), "region: must be one of 'start', 'reverse', 'all'"),
    (_del("state_dict"), "state_dict: missing"),
    (_set("model.input_lead", math.nan), "model.input_lead: must be a finite number"),
    (_set("model.input_lead", 9.0), "model.input_lead: must be in [0, 4] samples"),
    (_set("model.residual", "yes"), "model.residual: must be true or false"),
    (_set("model.hidden", "3"), "model.hidden: must be a finite number"),
    (_set("model.bogus", 1), "model: unknown field 'bogus'"),
    (_del("nominal_friction.Fc"), "nominal_friction.Fc: missing"),
    (_set("nominal_friction.sigma0", math.inf), "nominal_friction.sigma0: must be a finite number"),
    (_set("nominal_friction.Fc", -1.0), "nominal_friction.Fc: must be > 0"),
    (_set("epoch", -1), "epoch: must be an integer >= 0"),
    (_set("nominal_plant.J", 0.0), "nominal_plant.J: must be a finite number > 0"),
    (_set("nominal_sensor", "radar"), "nominal_sensor: must be one of 'none', 'alpha_beta'"),
    (_set("history.elapsed_s", math.nan), "history.elapsed_s: must be a finite number >= 0 s"),
    (_set("history.cost", "low"), "history.cost: must be a list of numbers"),
    (_set("history.init_report.identified.Fc", math.nan), "history.init_report.identified.Fc: must be a finite number"),
    (_set("history.init_report.identified.colour", 1.0), "history.init_report.identified.colour: must be a LuGre"),
    (_set("log", {"offset": math.nan}), "log.offset: must be a finite number"),
    (_set("log", {"path": "x"}), "log.offset: missing"),
    (_set("history.extra", torch.Size([2])), None),  # a tuple of ints: plain enough
    (_set("history.extra", torch.float64), "history.extra: must be tensors and plain data"),
]


@pytest.mark.parametrize("mutate, message", CASES)
def test_each_value_is_validated_with_its_field_named(base, tmp_path, mutate, message):
    ck = torch.load(base / "start.pt", weights_only=True)
    mutate(ck)
    path = tmp_path / "bad.pt"
    torch.save(ck, path)
    if message is None:
        load_checkpoint(path, "start_checkpoint")
        return
    for call in (lambda: load_checkpoint(path, "start_checkpoint"),
                 lambda: model_from_checkpoint(ck, "start_checkpoint"),
                 lambda: validate_checkpoint(ck, "start_checkpoint")):
        with pytest.raises(ConfigError) as info:
            call()
        assert str(info.value).startswith(f"start_checkpoint: {message}"), str(info.value)


@pytest.mark.parametrize("script, args, mutate, field, message", [
    ("compensate.py", ["start_checkpoint={bad}", "reverse_checkpoint={base}/reverse.pt"], _weight(math.nan),
     "start_checkpoint", "state_dict.theta_nn.hidden_layer.weight: must be finite"),
    ("simulate.py", ["compensator=mbnn", "blend.default=start", "start_checkpoint={bad}"], _set("dt", "abc"),
     "start_checkpoint", "dt: must be a finite number > 0 s"),
    ("export.py", ["blend.default=start", "start_checkpoint={bad}"], _set("model.input_lead", math.nan),
     "start_checkpoint", "model.input_lead: must be a finite number"),
    ("evaluate.py", ["checkpoint={bad}", "data=emps", "data.path={tmp}/none.mat"], _del("region"), "checkpoint",
     "region: missing"),
    ("evaluate.py", ["checkpoint={bad}", "data=emps", "data.path={tmp}/none.mat"], _set("log.offset", math.nan),
     "checkpoint", "log.offset: must be a finite number"),
])
def test_scripts_name_the_bad_value(base, tmp_path, script, args, mutate, field, message):
    if script == "export.py":
        pytest.importorskip("onnx")
    src = base / ("log.pt" if script == "evaluate.py" else "start.pt")
    ck = torch.load(src, weights_only=True)
    mutate(ck)
    bad = tmp_path / "bad.pt"
    torch.save(ck, bad)
    args = [a.format(bad=bad, base=base, tmp=tmp_path) for a in args] + [f"hydra.run.dir={tmp_path / 'out'}"]
    assert_refused(run(script, *args), field, f"error: {field}: {message}")
    assert not (tmp_path / "out").exists()


def test_evaluate_needs_the_nominal_plant(base, tmp_path):
    ck = torch.load(base / "log.pt", weights_only=True)
    del ck["nominal_plant"]
    bad = tmp_path / "bad.pt"
    torch.save(ck, bad)
    assert_refused(run("evaluate.py", f"checkpoint={bad}", "data=emps", f"data.path={tmp_path}/none.mat",
                       f"hydra.run.dir={tmp_path / 'out'}"), "checkpoint", "nominal_plant: missing")


def test_resume_validates_the_optimizer_state_before_any_work(base, tmp_path):
    """fit(resume=True): a Levenberg-Marquardt damping that is not a finite number > 0, or the state of another
    optimizer, is one ConfigError naming resume, before the records are made."""
    cfg = TrainConfig(model=MBNNConfig(hidden=2), region=RegionConfig.preset("start"), resume=True)
    ck = torch.load(base / "start.pt", weights_only=True)
    for state, message in (({"lam": math.nan}, "resume: optimizer.lam: must be a finite number > 0"),
                           ({}, "resume: optimizer.lam: must be a finite number > 0")):
        (tmp_path / "checkpoint.pt").unlink(missing_ok=True)
        torch.save({**ck, "optimizer": state}, tmp_path / "checkpoint.pt")
        with pytest.raises(ConfigError, match=f"^{message}".replace("(", r"\(")):
            fit(cfg, tmp_path, progress=False)
    torch.save({**ck, "optimizer": {"lam": 0.01}}, tmp_path / "checkpoint.pt")
    adam = TrainConfig(model=MBNNConfig(hidden=2), region=RegionConfig.preset("start"),
                       optim=OptimConfig.preset("adam"), resume=True)
    torch.save({**ck, "optimizer": {"lam": 0.01}, "config": {**ck["config"], "optim": asdict(adam.optim)}},
               tmp_path / "checkpoint.pt")
    with pytest.raises(ConfigError, match="^resume: optimizer: the state does not fit optim.name='adam'"):
        fit(adam, tmp_path, progress=False)
    history = dict(ck["history"])
    del history["lr"]
    torch.save({**ck, "history": history}, tmp_path / "checkpoint.pt")
    with pytest.raises(ConfigError, match="^resume: history.lr: missing"):
        fit(cfg, tmp_path, progress=False)
