"""Checkpoints of a trained MBNN (``checkpoint.pt``): save, load, validate, convert, rebuild the network.

A checkpoint is a dict with ``format == "lugre_torch.mbnn/1"``: the state_dict, the optimizer state, the
training history, the resolved config, the region, the model config, the nominal friction and sample time
the network was built for, the sensor model (``nominal_sensor``) and the nominal plant (J, B) the cost ran
through (the keys and their types: docs/checkpoints.md).

It holds tensors and plain data only (numbers, strings, bools, None, lists, dicts): ``save_checkpoint``
converts what it is given (``_plain``) and ``load_checkpoint`` reads with ``torch.load(weights_only=True)``,
so loading a file never runs code from it. A file that needs anything else to load is refused in one line
(``ConfigError`` naming the argument it came from); one of the previous format (numpy values pickled in it)
says how to convert it: ``python scripts/convert_checkpoint.py PATH [OUT]`` (``convert_checkpoint``, for
files one trusts only: it loads with ``weights_only=False``). Every value read is validated as a config
value is (``validate_checkpoint``): finite weights, a positive sample time, a known region, ...
"""
from __future__ import annotations

import math
import pickle
import re
import shlex
import sys
from collections.abc import Mapping
from dataclasses import asdict, fields, is_dataclass
from pathlib import Path

import numpy as np
import torch

from ..errors import ConfigError, require
from ..files import atomic
from ..physics import layout as L
from ..physics.params import LuGre, Stage
from .mbnn import LuGreMBNN, MBNNConfig
from .records import REGIONS  # the command families a network is trained on (region.name)

CHECKPOINT = "checkpoint.pt"
FORMAT = "lugre_torch.mbnn/1"
NOMINAL_SENSORS = ("none", "alpha_beta")  # records.RegionConfig.nominal_sensor
REQUIRED = ("region", "dt", "state_dict", "model", "nominal_friction")  # what rebuilding the network needs
PLAIN = "tensors and plain data (numbers, strings, bools, None, lists, dicts)"
# what the previous format pickled beyond plain data: numpy scalars and arrays (numpy 1 and 2 names), their
# reconstructors only (a lossless conversion); a file that pickles any other global is refused, by the
# conversion too (numpy.* as a whole is not safe: numpy.testing holds an exec)
PREVIOUS_FORMAT_GLOBALS = frozenset(f"numpy.{core}.multiarray.{name}" for core in ("core", "_core")
                                    for name in ("scalar", "_reconstruct")) | {"numpy.dtype", "numpy.ndarray"}
CONVERT = "python scripts/convert_checkpoint.py"


# --- writing ------------------------------------------------------------------------------------------------

def _plain(obj, where: str = "checkpoint"):
    """``obj`` as tensors and plain data: numpy scalars become Python numbers, numpy arrays and tuples lists,
    dataclasses and mappings dicts (keys str or int), tensors detached plain CPU tensors. TypeError naming
    ``where`` (the dotted key) for anything else."""
    if obj is None or type(obj) in (bool, int, float, str):
        return obj
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj)
    if isinstance(obj, str):
        return str(obj)
    if isinstance(obj, torch.Tensor):
        return obj.detach().cpu().as_subclass(torch.Tensor)
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist(), where)
    if is_dataclass(obj) and not isinstance(obj, type):
        return _plain({f.name: getattr(obj, f.name) for f in fields(obj)}, where)
    if isinstance(obj, Mapping):
        out = {}
        for key, value in obj.items():
            if isinstance(key, (bool, np.bool_)) or not isinstance(key, (str, int, np.integer)):
                raise TypeError(f"{where}: key {key!r} ({type(key).__name__}) is not a str or an int")
            key = str(key) if isinstance(key, str) else int(key)
            out[key] = _plain(value, f"{where}.{key}")
        return out
    if isinstance(obj, (list, tuple)):
        return [_plain(value, f"{where}[{i}]") for i, value in enumerate(obj)]
    raise TypeError(f"{where}: {type(obj).__module__}.{type(obj).__qualname__} is not {PLAIN}")


def save_checkpoint(path: Path, model: LuGreMBNN, opt, cfg_dict: dict, cfg, nominal: Stage, epoch: int,
                    history: dict, log: dict | None = None) -> None:
    """Write a checkpoint atomically (``files.atomic``): a kill never leaves a half-written one.

    ``cfg`` is the run's TrainConfig, ``nominal`` the nominal plant the cost ran through; ``log``
    what a recorded log's training adds (its force offset, file and sha256), stored under "log".
    Everything is stored as tensors and plain data (``_plain``: numpy values become Python numbers or
    lists, tuples lists, dataclasses dicts; TypeError for anything else), so it loads with
    ``weights_only=True``.
    """
    ck = _plain({
        "format": FORMAT, "region": cfg.region.name, "epoch": epoch,
        "state_dict": model.state_dict(), "optimizer": opt.state_dict(), "history": history,
        "config": cfg_dict, "model": asdict(cfg.model), "nominal_friction": asdict(cfg.plant.nominal.friction),
        "dt": cfg.plant.dt, "nominal_sensor": cfg.region.nominal_sensor,
        "nominal_plant": {"J": nominal.J, "B": nominal.B},
        "data": {"kind": cfg.data.kind, "name": cfg.data.name}, "objective": cfg.resolved_objective,
        **({"log": log} if log is not None else {}),
    })
    with atomic(path) as tmp:
        torch.save(ck, tmp)


# --- reading ------------------------------------------------------------------------------------------------

def _refused_globals(path: Path, exc: Exception) -> tuple[list[str], bool]:
    """The globals a safe load refused (read from the pickle's opcodes, nothing executed) and whether the list
    is complete (a zip checkpoint: all of them; another file: the first one the error names)."""
    try:
        return sorted(torch.serialization.get_unsafe_globals_in_checkpoint(path)), True
    except Exception:  # noqa: BLE001 - not a zip checkpoint: the name in the unpickler's message
        return re.findall(r"GLOBAL (\S+) was not an allowed global", str(exc))[:1], False


def _refusal(path: Path, field_name: str, exc: Exception) -> str:
    names, complete = _refused_globals(path, exc)
    where = f"{field_name}: {str(path)!r}"
    if not names:
        return f"{where} is not a lugre_torch checkpoint (UnpicklingError)"
    if complete and set(names) <= PREVIOUS_FORMAT_GLOBALS:
        return (f"{where} is in the previous checkpoint format (it pickles {', '.join(names)}, which a safe load "
                f"refuses); if you trust the file, convert it once: {CONVERT} {shlex.quote(str(path))}")
    return (f"{where} is refused: loading it would call {', '.join(names)} (a checkpoint holds {PLAIN} only; "
            "nothing in it was run)")


def load_checkpoint(path: Path, field_name: str = "checkpoint") -> dict:
    """Read a checkpoint written by ``save_checkpoint`` (``torch.load(weights_only=True)``: nothing in the file is
    run) and validate it (``validate_checkpoint``); ConfigError naming ``field_name`` if it is not one."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{field_name}: no such file {str(path)!r}")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        raise ConfigError(_refusal(path, field_name, exc)) from None
    except Exception as exc:  # noqa: BLE001 - any unreadable file is the same user error
        raise ConfigError(f"{field_name}: {str(path)!r} is not a lugre_torch checkpoint ({type(exc).__name__})") from None
    if not isinstance(ck, dict) or ck.get("format") != FORMAT:
        raise ConfigError(f"{field_name}: {str(path)!r} is not a lugre_torch MBNN checkpoint")
    return validate_checkpoint(ck, field_name)


# --- validation ---------------------------------------------------------------------------------------------

def _real(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _finite(value) -> bool:
    return _real(value) and math.isfinite(value)


def _check_plain(obj, where: str = "") -> None:
    """ConfigError naming the dotted key of the first value that is not tensors and plain data."""
    if obj is None or isinstance(obj, (bool, int, float, str)) or type(obj) in (torch.Tensor, torch.nn.Parameter):
        return
    if isinstance(obj, dict):
        for key, value in obj.items():
            if isinstance(key, bool) or not isinstance(key, (str, int)):
                raise ConfigError(f"{where or 'keys'}: key {key!r} must be a str or an int")
            _check_plain(value, f"{where}.{key}" if where else str(key))
        return
    if isinstance(obj, (list, tuple)):
        for i, value in enumerate(obj):
            _check_plain(value, f"{where}[{i}]")
        return
    raise ConfigError(f"{where}: must be {PLAIN} (got {type(obj).__module__}.{type(obj).__qualname__})")


def _dict(ck: dict, key: str, where: str) -> dict:
    value = ck[key]
    require(isinstance(value, dict), f"{where}.{key}" if where else key, "a dict", type(value).__name__)
    return value


def _present(d: dict, keys, where: str) -> None:
    for key in keys:
        if key not in d:
            raise ConfigError(f"{where}.{key}: missing")


def _numbers(d: dict, where: str, allowed: str = "a finite number", ok=_finite) -> None:
    for key, value in d.items():
        require(ok(value), f"{where}.{key}", allowed, value)


def _model_config(d: dict) -> MBNNConfig:
    """``MBNNConfig`` of a checkpoint's ``model`` dict, each value of its field's type, validated."""
    defaults = MBNNConfig()
    names = {f.name for f in fields(MBNNConfig)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise ConfigError(f"model: unknown field {unknown[0]!r} (not an MBNNConfig field)")
    for key, value in d.items():
        default = getattr(defaults, key)
        if isinstance(default, bool):
            require(isinstance(value, bool), f"model.{key}", "true or false", value)
        elif isinstance(default, list):
            require(isinstance(value, list) and all(isinstance(v, str) for v in value), f"model.{key}",
                    "a list of names", value)
        elif isinstance(default, str):
            require(isinstance(value, str), f"model.{key}", "a string", value)
        else:  # numbers, and the hidden_* overrides (None or an integer)
            require((value is None and default is None) or _finite(value), f"model.{key}", "a finite number", value)
    # checkpoints without model.input_lead were trained on v_meas itself
    return MBNNConfig(**{"input_lead": 0.0, **d}).validate("model")


def _validate(ck: dict) -> None:
    """``validate_checkpoint`` without the argument's name in front (ConfigError ``<key>: ...``)."""
    for key in REQUIRED:
        if key not in ck:
            raise ConfigError(f"{key}: missing (not written by lugre_torch's fit)")
    require(isinstance(ck["region"], str) and ck["region"] in REGIONS, "region",
            "one of " + ", ".join(map(repr, REGIONS)), ck["region"])
    require(_finite(ck["dt"]) and ck["dt"] > 0, "dt", "a finite number > 0 s", ck["dt"])
    states = _dict(ck, "state_dict", "")
    for name, value in states.items():
        require(isinstance(value, torch.Tensor), f"state_dict.{name}", "a tensor", type(value).__name__)
        if value.is_floating_point() or value.is_complex():
            bad = int((~torch.isfinite(value)).sum())
            if bad:
                raise ConfigError(f"state_dict.{name}: must be finite (got {bad} non-finite of {value.numel()} "
                                  "values)")
    _model_config(_dict(ck, "model", ""))
    friction = _dict(ck, "nominal_friction", "")
    _present(friction, [f.name for f in fields(LuGre)], "nominal_friction")
    _numbers(friction, "nominal_friction")
    try:
        LuGre(**friction).validate("nominal_friction")
    except TypeError as exc:
        raise ConfigError(f"nominal_friction: {str(exc).splitlines()[0]}") from None
    if "epoch" in ck:
        require(type(ck["epoch"]) is int and ck["epoch"] >= 0, "epoch", "an integer >= 0", ck["epoch"])
    for key in ("optimizer", "config"):
        if key in ck:
            _dict(ck, key, "")
    for key, allowed in (("nominal_sensor", NOMINAL_SENSORS), ("objective", None)):
        if key in ck:
            value = ck[key]
            require(isinstance(value, str) and (allowed is None or value in allowed), key,
                    "a string" if allowed is None else "one of " + ", ".join(map(repr, allowed)), value)
    if "nominal_plant" in ck:
        plant = _dict(ck, "nominal_plant", "")
        _present(plant, ("J", "B"), "nominal_plant")
        for key in ("J", "B"):
            require(_finite(plant[key]) and plant[key] > 0, f"nominal_plant.{key}", "a finite number > 0",
                    plant[key])
    if "data" in ck:
        data = _dict(ck, "data", "")
        for key in ("kind", "name"):
            if key in data:
                require(isinstance(data[key], str), f"data.{key}", "a string", data[key])
    if "history" in ck:
        _history(_dict(ck, "history", ""))
    if "log" in ck:
        log = _dict(ck, "log", "")
        _present(log, ("offset",), "log")
        require(_finite(log["offset"]), "log.offset", "a finite number (N)", log["offset"])
        for key in ("path", "sha256"):
            if key in log:
                require(isinstance(log[key], str), f"log.{key}", "a string", log[key])
        if "dt" in log:
            require(_finite(log["dt"]) and log["dt"] > 0, "log.dt", "a finite number > 0 s", log["dt"])
        if "train_span_s" in log:
            span = log["train_span_s"]
            require(isinstance(span, list) and len(span) == 2 and all(map(_finite, span)), "log.train_span_s",
                    "two finite numbers (s)", span)


def _history(h: dict) -> None:
    for key in ("cost", "heldout_cost", "lr", "grad_norm", "select"):  # a diverged epoch may hold inf or nan
        if key in h:
            require(isinstance(h[key], list) and all(map(_real, h[key])), f"history.{key}", "a list of numbers",
                    h[key])
    for key in ("initial_cost", "diverged_cost"):
        if key in h:
            require(_real(h[key]), f"history.{key}", "a number", h[key])
    if "elapsed_s" in h:
        require(_finite(h["elapsed_s"]) and h["elapsed_s"] >= 0, "history.elapsed_s", "a finite number >= 0 s",
                h["elapsed_s"])
    for key in ("selected_epoch", "diverged_epoch"):
        if key in h:
            require(type(h[key]) is int and h[key] >= 0, f"history.{key}", "an integer >= 0", h[key])
    if "init_report" in h:
        report = _dict(h, "init_report", "history")
        lugre = {f.name for f in fields(LuGre)}
        if "identified" in report:
            found = _dict(report, "identified", "history.init_report")
            for key in found:
                require(key in lugre, f"history.init_report.identified.{key}", "a LuGre parameter "
                        f"({', '.join(sorted(lugre))})")
            _numbers(found, "history.init_report.identified")
        if "identified_plant" in report:
            _numbers(_dict(report, "identified_plant", "history.init_report"), "history.init_report.identified_plant",
                     "a finite number > 0", lambda v: _finite(v) and v > 0)


def validate_checkpoint(ck: dict, field_name: str = "checkpoint") -> dict:
    """``ck`` if every value a reader uses is valid: tensors and plain data only, the keys the network needs
    (``REQUIRED``), finite weights, a finite sample time > 0, a known region, a model config that validates,
    the nominal friction's parameters, and where present the epoch, the nominal plant, the history's numbers and
    init report, the log's force offset; otherwise ConfigError ``<field_name>: <key>: ...``."""
    if not isinstance(ck, dict):
        raise ConfigError(f"{field_name}: must be a dict (got {type(ck).__name__})")
    try:
        _check_plain(ck)
        _validate(ck)
    except ConfigError as exc:
        raise ConfigError(f"{field_name}: {exc}") from None
    return ck


def require_keys(ck: dict, keys, field_name: str = "checkpoint") -> None:
    """ConfigError ``<field_name>: <key>: missing`` for the first of ``keys`` (dotted: ``history.cost``) a
    validated checkpoint lacks: those a reader needs beyond ``REQUIRED`` (e.g. evaluate.py's nominal_plant)."""
    for key in keys:
        d = ck
        for part in key.split("."):
            if not isinstance(d, dict) or part not in d:
                raise ConfigError(f"{field_name}: {key}: missing (not written by lugre_torch's fit)")
            d = d[part]


def model_from_checkpoint(ck: dict, field_name: str = "checkpoint") -> LuGreMBNN:
    """Rebuild the trained network stored in a checkpoint (a dict from ``load_checkpoint``), validated first."""
    validate_checkpoint(ck, field_name)
    mcfg = MBNNConfig(**{"input_lead": 0.0, **ck["model"]})
    try:
        model = LuGreMBNN(mcfg, LuGre(**ck["nominal_friction"]), ck["dt"], ck["region"] == "start")
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{field_name}: the checkpoint's model does not build ({str(exc).splitlines()[0]})") from None
    state = dict(ck["state_dict"])
    prior = state.get("prior")
    if isinstance(prior, torch.Tensor) and prior.ndim == 1 and L.R_SPAN <= prior.numel() < L.N_PRIOR:
        # saved before the correction span (9 fields) or the rest speed (10): none
        state["prior"] = torch.cat([prior, prior.new_zeros(L.N_PRIOR - prior.numel())])
    try:
        model.load_state_dict(state)
    except RuntimeError as exc:
        raise ConfigError(f"{field_name}: weights do not match the model config ({str(exc).splitlines()[0]})") from None
    return model


def load_model(path: Path | str, field_name: str = "checkpoint") -> LuGreMBNN:
    """The trained network of a ``checkpoint.pt`` file."""
    return model_from_checkpoint(load_checkpoint(Path(path), field_name), field_name)


# --- conversion of the previous format ----------------------------------------------------------------------

TRUST_WARNING = ("warning: convert_checkpoint loads {path} with torch.load(weights_only=False), which runs any code "
                 "the file holds: run it only on files you trust (your own training runs)")


def convert_checkpoint(path: Path | str, out: Path | str | None = None) -> Path:
    """Rewrite a checkpoint of the previous format (numpy values pickled in it) as tensors and plain data.

    Loads ``path`` with ``torch.load(weights_only=False)``: ONLY for files one trusts (it prints a warning
    saying so to stderr first). A file whose pickle names any global beyond the previous format's numpy
    reconstructors (``PREVIOUS_FORMAT_GLOBALS``, read from its opcodes first) is refused unloaded. Converts
    it (``_plain``), validates it (``validate_checkpoint``), writes it to ``out`` (default: ``path`` itself)
    atomically and checks that it loads with ``load_checkpoint`` before it replaces anything. Returns the
    path written; ConfigError (``path: ...``) if the file is not a lugre_torch checkpoint.
    """
    path = Path(path)
    out = path if out is None else Path(out)
    print(TRUST_WARNING.format(path=str(path)), file=sys.stderr, flush=True)
    if not path.is_file():
        raise ConfigError(f"path: no such file {str(path)!r}")
    try:  # the pickle's globals, read from its opcodes (nothing run): the previous format's numpy ones only
        names = sorted(set(torch.serialization.get_unsafe_globals_in_checkpoint(path)) - PREVIOUS_FORMAT_GLOBALS)
    except Exception as exc:  # noqa: BLE001 - not a zip file of torch.save: none lugre_torch wrote
        raise ConfigError(f"path: {str(path)!r} is not a torch checkpoint ({type(exc).__name__})") from None
    if names:
        raise ConfigError(f"path: {str(path)!r} is refused: loading it would call {', '.join(names)}, which no "
                          "lugre_torch checkpoint holds (not converted; nothing in it was run)")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is the same user error
        raise ConfigError(f"path: {str(path)!r} is not a torch checkpoint ({type(exc).__name__})") from None
    if not isinstance(ck, Mapping) or ck.get("format") != FORMAT:
        raise ConfigError(f"path: {str(path)!r} is not a lugre_torch MBNN checkpoint (format {FORMAT!r})")
    try:
        ck = _plain(ck)
    except TypeError as exc:
        raise ConfigError(f"path: {str(path)!r} holds a value that is not plain data ({exc})") from None
    validate_checkpoint(ck, "path")
    require(out.parent.is_dir(), "out", "a path in an existing directory", str(out))
    with atomic(out) as tmp:
        torch.save(ck, tmp)
        load_checkpoint(tmp, "out")  # what was written loads safely, before it replaces anything
    return out


def convert_main(argv: list[str] | None = None) -> int:
    """The body of ``scripts/convert_checkpoint.py PATH [OUT]``: ``convert_checkpoint`` with one ``error: ...`` line
    and exit status 2 for bad input."""
    import argparse

    parser = argparse.ArgumentParser(
        prog="convert_checkpoint.py",
        description="Rewrite a lugre_torch checkpoint of the previous format (numpy values pickled in it) as tensors "
                    "and plain data, which every script loads with torch.load(weights_only=True). The conversion "
                    "itself loads PATH with weights_only=False: run it only on files you trust.")
    parser.add_argument("path", metavar="PATH", help="the checkpoint.pt to convert")
    parser.add_argument("out", metavar="OUT", nargs="?", help="where to write the converted checkpoint "
                        "(default: PATH itself, replaced atomically)")
    args = parser.parse_args(argv)
    try:
        written = convert_checkpoint(args.path, args.out)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"converted {args.path} -> {written} ({FORMAT}: tensors and plain data, loads with weights_only=True)")
    return 0
