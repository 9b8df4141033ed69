"""Real-time deployment (``scripts/export.py``): the trained compensator as C99 and as ONNX.

Two ways in:
- ``start_checkpoint=`` / ``reverse_checkpoint=``: the two networks of the simulated stage blended by
  ``blend.default`` (time, eqs 39-40 | state | start, reverse: one of them alone) at ``plant.dt``. The blend,
  t1 and t2 left unset (null) are the ones the tables used: ``selection.chosen`` (``blend_default``,
  ``blend_t1``, ``blend_t2``) of a reproduce run's ``results.json``, read from ``results=PATH`` (the file or
  its run directory) or else from beside the checkpoints (reproduce writes ``selected_start.pt``,
  ``selected_reverse.pt`` and ``results.json`` into one run directory); without one, time, 0.4 s, 0.6 s.
  A value given on the command line (``blend.t1=0.3``) always wins.
- ``checkpoint=``: one network alone (``deploy.NETWORK``), of any region, e.g. one trained on a
  recorded log (``scripts/train.py data=emps region=all``), at its own sample time (the record's) and with
  its own inputs; F = T_f, clipped at ``blend.estimate_limit_fs`` times the Fs of the friction it was built
  on (its identified LuGre). No blend.

Writes into the run directory ``lugre_mbnn.h``, ``lugre_mbnn.c`` (``deploy.c_header``,
``c_source``), ``lugre_mbnn.onnx`` (``onnx_model``) and ``export.json``. Everything is generated
and checked in memory first, then each file is written under a temporary name and renamed, so a
failure leaves no half-written file.
"""
from __future__ import annotations

import dataclasses
import hashlib
import importlib.util
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Optional

from ..errors import ConfigError, require
from ..deploy import (BLENDS, NETWORK, ONNX_IR_VERSION, ONNX_OPSET, SLOT_NAMES, StepSpec, c_header, c_source,
                      onnx_model, single_arrays)
from ..deploy.step import _step_signature
from ..physics import layout as L
from ..physics.loop import Controller, PlantConfig
from ..physics.sensors import Sensors
from .baselines import BlendParams, identified_prior, mbnn_compensator
from .networks import Network, load_networks, network_arrays, require_checkpoints, sha256

FILES = ("lugre_mbnn.h", "lugre_mbnn.c", "lugre_mbnn.onnx", "export.json")
RESULTS = "results.json"  # what reproduce.py writes beside selected_start.pt and selected_reverse.pt
CHOSEN = ("default", "t1", "t2")  # the blend fields a reproduce run's selection chooses (selection.chosen blend_*)
DEFAULTS = {"default": "time", "t1": BlendParams.t1, "t2": BlendParams.t2}  # without a choice to take


def refuse_blend_name(argv: list[str]) -> None:
    """``blend=<name>`` (the blend's name before blend.* held the blend's parameters too) on export.py's or
    simulate.py's command line: one line naming blend.default, exit 2 (Hydra's own line says only that a string
    is not a blend group)."""
    import sys

    for arg in argv:
        key, _, value = arg.partition("=")
        if _ and key.lstrip("+~") == "blend":
            print(f"error: blend: no longer the blend's name; use blend.default={value}", file=sys.stderr)
            sys.exit(2)


@dataclass
class NetworkBlend(BlendParams):
    """``BlendParams`` (compensate.py's ``blend.*``: times in s, velocities in m/s) and which blend of the
    two networks is run: ``default`` time (eqs 39-40) | state | start | reverse (that network alone)."""

    default: str = "time"

    def validate(self, path: str = "blend") -> "NetworkBlend":
        require(self.default in BLENDS, f"{path}.default", f"one of {', '.join(BLENDS)}", self.default)
        super().validate(path)
        return self


@dataclass
class ExportBlend(NetworkBlend):
    """``NetworkBlend`` whose ``default``, ``t1`` and ``t2`` may be left null: then they are the reproduce run's
    choice (``selection.chosen`` of its results.json), else time, 0.4 s, 0.6 s (``ExportConfig.resolve_blend``)."""

    default: Optional[str] = None
    t1: Optional[float] = None
    t2: Optional[float] = None

    def validate(self, path: str = "blend") -> "ExportBlend":  # the resolved blend is validated (NetworkBlend)
        return self


@dataclass
class Chosen:
    """A reproduce run's choice of the blend (``selection.chosen`` of its results.json) and where it was read."""

    path: str
    default: str
    t1: float
    t2: float
    epochs: dict  # region -> the epoch of the network chosen (start_epochs, reverse_epochs), where recorded


def read_chosen(path: Path, required: bool) -> Optional[Chosen]:
    """``selection.chosen`` of ``path``; ConfigError naming ``results`` if the file is unreadable, or if it holds
    no choice and ``required`` (None when not ``required``: a results.json of a run without selection)."""
    where = f"results: {str(path)!r}"
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{where}: no such file (a reproduce run's results.json, or its run directory)") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ConfigError(f"{where} is not readable JSON ({str(exc).splitlines()[0]})") from None
    chosen = data.get("selection", {}).get("chosen") if isinstance(data, dict) and isinstance(
        data.get("selection"), dict) else None
    if not isinstance(chosen, dict):
        if required:
            raise ConfigError(f"{where} holds no selection.chosen (the results.json of a reproduce run with "
                              "selection.enabled=true)")
        return None
    d, t1, t2 = chosen.get("blend_default"), chosen.get("blend_t1"), chosen.get("blend_t2")
    real = lambda x: isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)  # noqa: E731
    if d not in ("time", "state") or not (real(t1) and real(t2) and 0 <= t1 < t2):
        raise ConfigError(f"{where}: selection.chosen must hold blend_default time or state and finite "
                          f"0 <= blend_t1 < blend_t2 (got {d!r}, {t1!r}, {t2!r})")
    epochs = {name: chosen[f"{name}_epochs"] for name in SLOT_NAMES if isinstance(chosen.get(f"{name}_epochs"), int)}
    return Chosen(str(path), d, float(t1), float(t2), epochs)


@dataclass
class ExportConfig:
    plant: PlantConfig = field(default_factory=PlantConfig)  # dt, and the nominal friction the blend defaults use
    start_checkpoint: str = ""  # checkpoint.pt of a region=start training run (or reproduce's selected_start.pt)
    reverse_checkpoint: str = ""  # checkpoint.pt of a region=reverse training run (or selected_reverse.pt)
    checkpoint: str = ""  # or one network alone, of any region (a log's: data=emps region=all), at its own dt
    results: str = ""  # a reproduce run's results.json (or its directory) whose chosen blend to take; "": beside
    blend: ExportBlend = field(default_factory=ExportBlend)  # as compensate.py's blend.*; null: the chosen
    overwrite: bool = False  # allow a new run into a directory that holds a finished run's outputs

    def validate(self) -> "ExportConfig":
        if importlib.util.find_spec("onnx") is None:
            raise ConfigError("onnx: not installed; the export writes an ONNX graph (pip install -e '.[export]')")
        if self.checkpoint:
            for key in ("start_checkpoint", "reverse_checkpoint", "results"):
                require(not getattr(self, key), key, "empty with checkpoint=PATH (one network alone; start_checkpoint "
                        "and reverse_checkpoint export a blend)", getattr(self, key))
            require(self.blend.default is None, "blend.default", "unset with checkpoint=PATH (one network alone, "
                    "no blend)", self.blend.default)
        self.resolve_blend()
        self.plant.check_memory(0.0, 0.0, "plant.dt")  # plant.dt and plant.max_memory_gb (no signals here)
        self.plant.loop(Sensors(), Controller())
        return self

    def chosen(self) -> Optional[Chosen]:
        """The reproduce run's choice to take (see the module docstring), or None."""
        if self.results:
            path = Path(self.results)
            return read_chosen(path / RESULTS if path.is_dir() else path, required=True)
        given = [p for p in (self.start_checkpoint, self.reverse_checkpoint) if p]
        if self.checkpoint or not given or all(getattr(self.blend, k) is not None for k in CHOSEN):
            return None
        folders = {Path(p).absolute().parent for p in given}
        beside = folders.pop() / RESULTS if len(folders) == 1 else None
        return read_chosen(beside, required=False) if beside is not None and beside.is_file() else None

    def resolve_blend(self) -> tuple[NetworkBlend, Optional[Chosen], list[str]]:
        """(the blend exported, validated; the choice it took values from; the fields it took)."""
        chosen = self.chosen()
        values, taken = {}, []
        for key in CHOSEN:
            given = getattr(self.blend, key)
            if given is None and chosen is not None:
                values[key] = getattr(chosen, key)
                taken.append(key)
            else:
                values[key] = DEFAULTS[key] if given is None else given
        blend = NetworkBlend(**{**asdict(self.blend), **values}).validate("blend")
        if not self.checkpoint:
            require_checkpoints(blend.default, self.start_checkpoint, self.reverse_checkpoint)
        return blend, chosen, taken


def _single(cfg: ExportConfig, blend: NetworkBlend) -> tuple[StepSpec, dict[int, Network], dict]:
    """``checkpoint=``: the network alone at its checkpoint's dt, and what it was trained on."""
    from ..learning.checkpoint import load_checkpoint, model_from_checkpoint
    from ..physics.params import LuGre

    path = Path(cfg.checkpoint)
    ck = load_checkpoint(path, "checkpoint")
    model = model_from_checkpoint(ck, "checkpoint")
    net = Network(model, str(path.resolve()), sha256(path), ck.get("epoch"))
    prior = identified_prior(model, ck.get("history", {}).get("init_report"), LuGre(**ck["nominal_friction"]))
    fs = float(prior[L.R_FS]) if prior is not None else float(ck["nominal_friction"]["Fs"])
    comp = dataclasses.replace(mbnn_compensator("mbnn_start", blend, cfg.plant), estimate_limit=blend.estimate_limit_fs * fs)
    data, log = ck.get("data", {"kind": "simulated", "name": "simulated"}), ck.get("log")
    record = {"kind": data.get("kind"), "name": data.get("name"), "region": ck["region"], "dt_s": ck["dt"]}
    if isinstance(log, dict):
        record.update({k: log[k] for k in ("path", "sha256", "train_span_s", "offset") if k in log})
    provenance = {NETWORK: {"path": net.path, "sha256": net.sha256,
                            **({"record": {"name": record["name"], "path": record["path"], "sha256": record.get("sha256", "-")}}
                               if "path" in record else {})}}
    spec = StepSpec(single_arrays(model.export(), 0), NETWORK, comp, float(ck["dt"]), provenance)
    limit = {"estimate_limit_N": spec.q[L.Q_CLIP], "estimate_limit_fs": blend.estimate_limit_fs, "Fs_N": fs,
             "Fs_of": "the network's identified LuGre" if prior is not None else "the checkpoint's nominal friction"}
    return spec, {0: net}, {"record": record, "limit": limit}


def _pair(cfg: ExportConfig, blend: NetworkBlend, chosen: Optional[Chosen]) -> tuple[StepSpec, dict[int, Network]]:
    networks = load_networks(blend.default, cfg.start_checkpoint, cfg.reverse_checkpoint, cfg.plant.dt)
    if chosen is not None:  # the choice is of these networks: the epochs it chose are the checkpoints'
        for slot, n in networks.items():
            name = SLOT_NAMES[slot]
            want = chosen.epochs.get(name)
            if want is not None and n.epoch is not None and want != n.epoch:
                raise ConfigError(f"results: {chosen.path!r} chose the {name} network at epoch {want}, but "
                                  f"{name}_checkpoint holds epoch {n.epoch}: not the networks of that run (pass "
                                  "results= of their run, or blend.default, blend.t1, blend.t2)")
    kind = BLENDS[blend.default][0]
    provenance = {SLOT_NAMES[s]: {"path": n.path, "sha256": n.sha256} for s, n in networks.items()}
    spec = StepSpec(network_arrays(networks), blend.default, mbnn_compensator(kind, blend, cfg.plant), cfg.plant.dt,
                    provenance)
    return spec, networks


def build(cfg: ExportConfig) -> tuple[StepSpec, dict[str, bytes]]:
    """The step and the four files' contents (nothing written)."""
    import onnx

    blend, chosen, taken = cfg.resolve_blend()
    extra: dict = {}
    if cfg.checkpoint:
        spec, networks, extra = _single(cfg, blend)
        params = extra.pop("limit")
    else:
        spec, networks = _pair(cfg, blend, chosen)
    files = {"lugre_mbnn.h": c_header(spec).encode(), "lugre_mbnn.c": c_source(spec).encode(),
             "lugre_mbnn.onnx": onnx_model(spec).SerializeToString()}
    onnx.checker.check_model(onnx.load_from_string(files["lugre_mbnn.onnx"]), full_check=True)
    q = spec.q
    M = len(spec.slots)
    state = spec.blend == "state"
    if not cfg.checkpoint:
        params = {"t1_s": q[L.Q_T1], "t2_s": q[L.Q_T2], "exit_velocity_m_s": q[L.Q_VEXIT],
                  "standstill_velocity_m_s": q[L.Q_VSTILL], "rearm_time_s": q[L.Q_REARM],
                  "blend_time_s": q[L.Q_BLEND], "estimate_limit_N": q[L.Q_CLIP], "config": asdict(blend),
                  "chosen_from": chosen.path if chosen is not None else None,
                  "taken_from_results": [f"blend.{k}" for k in taken]}
    info = {
        "format": "lugre_torch.export/1",
        "blend": spec.blend, "compensator_kind": spec.compensator.kind, "dt_s": spec.dt, "sample_rate_hz": 1.0 / spec.dt,
        "checkpoints": {spec.name(s): {"path": n.path, "sha256": n.sha256, "epoch": n.epoch}
                        for s, n in networks.items()},
        **extra,
        "networks": {spec.name(s): {
            "hidden": list(n.model.cfg.sizes()), "rows_computed": spec.hidden(s),
            "input_lead_samples": float(spec.arrays.lead[s]), "residual": bool(spec.arrays.prior[s, L.R_ON] > 0.5),
            "stribeck_prior": bool(spec.arrays.prior[s, L.R_STRIBECK] > 0.5), "sigma1_N_s_per_m": float(spec.arrays.sigma1[s]),
            "correction_span_m_s": float(spec.arrays.prior[s, L.R_SPAN]),
            "rest_speed_m_s": float(spec.arrays.prior[s, L.R_REST]),
            "abs_input": bool(n.model.cfg.abs_input), "activation_c": [float(x) for x in spec.arrays.c[s]],
            "inputs": list(n.model.cfg.inputs),
        } for s, n in networks.items()},
        "blend_parameters": params,
        "c": {"files": ["lugre_mbnn.h", "lugre_mbnn.c"], "standard": "C99, <math.h> only",
              "state": "lugre_mbnn_state", "functions": ["void lugre_mbnn_init(lugre_mbnn_state *s)",
                                                          "void lugre_mbnn_reset(lugre_mbnn_state *s)",
                                                          _step_signature(spec)]},
        "onnx": {"file": "lugre_mbnn.onnx", "opset": ONNX_OPSET, "ir_version": ONNX_IR_VERSION, "dtype": "float64",
                 "inputs": {"v_meas": [1], **({"x_meas": [1]} if spec.needs_position else {}), "t": [1], "v_prev": [2],
                            "z": [M], **({"blend_state": [3]} if state else {})},
                 "outputs": {"force": [1], "v_prev_next": [2], "z_next": [M],
                             **({"blend_state_next": [3]} if state else {}), "blend_weight": [1]}},
        "units": "SI: v_meas m/s, " + ("x_meas m, " if spec.needs_position else "") + "t s, force N, z m",
        "sha256": {name: hashlib.sha256(data).hexdigest() for name, data in files.items()},
    }
    files["export.json"] = (json.dumps(info, indent=2) + "\n").encode()
    return spec, files


def write_atomically(out: Path, files: dict[str, bytes]) -> None:
    """Every file under a temporary name first, then all renamed; on an error none is left behind."""
    tmps = []
    try:
        for name, data in files.items():
            tmp = out / f".{name}.tmp"
            tmps.append(tmp)
            tmp.write_bytes(data)
        for name, tmp in zip(files, tmps):
            tmp.replace(out / name)
    except OSError as exc:
        for tmp in tmps:
            if tmp.is_file():
                tmp.unlink()
        raise ConfigError(f"hydra.run.dir: cannot write into {str(out)!r} ({exc.strerror or exc})") from None


def main(cfg: ExportConfig, out: Path) -> dict:
    spec, files = build(cfg)
    write_atomically(out, files)
    info = json.loads(files["export.json"])
    nets = ", ".join(f"{name} {n['hidden']}" for name, n in info["networks"].items())
    b = info["blend_parameters"]
    how = f"blend.default={spec.blend}" if spec.blend != NETWORK else "one network"
    if spec.blend == "time":
        how += f" (t1 = {b['t1_s']:g} s, t2 = {b['t2_s']:g} s)"
    if b.get("chosen_from"):
        how += f"; {', '.join(b['taken_from_results'])} from {b['chosen_from']}"
    print(f"exported {how} ({nets} neurons; dt = {spec.dt:g} s): {', '.join(FILES)} -> {out}")
    return info
