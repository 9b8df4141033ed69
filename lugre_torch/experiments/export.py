"""Real-time deployment (``scripts/export.py``): the trained compensator as C99 and as ONNX.

Writes into the run directory ``lugre_mbnn.h``, ``lugre_mbnn.c`` (``learning.export.c_header``,
``c_source``), ``lugre_mbnn.onnx`` (``onnx_model``) and ``export.json``. Everything is generated
and checked in memory first, then each file is written under a temporary name and renamed, so a
failure leaves no half-written file.
"""
from __future__ import annotations

import hashlib
import importlib.util
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ..errors import ConfigError
from ..learning.export import (BLENDS, ONNX_IR_VERSION, ONNX_OPSET, SLOT_NAMES, StepSpec, _step_signature, c_header,
                               c_source, onnx_model)
from ..physics import _kernels as K
from ..physics.loop import Controller, PlantConfig
from ..physics.sensors import Sensors
from .baselines import BlendParams, mbnn_compensator
from .networks import load_networks, network_arrays, require_checkpoints

FILES = ("lugre_mbnn.h", "lugre_mbnn.c", "lugre_mbnn.onnx", "export.json")


@dataclass
class ExportConfig:
    plant: PlantConfig = field(default_factory=PlantConfig)  # dt, and the nominal friction the blend defaults use
    start_checkpoint: str = ""  # checkpoint.pt of a region=start training run
    reverse_checkpoint: str = ""  # checkpoint.pt of a region=reverse training run
    blend: str = "time"  # time (eqs 39-40) | state | start | reverse (one network alone)
    blending: BlendParams = field(default_factory=BlendParams)  # as compensate.py's blend.*
    overwrite: bool = False  # allow a new run into a directory that holds a finished run's outputs

    def validate(self) -> "ExportConfig":
        if importlib.util.find_spec("onnx") is None:
            raise ConfigError("onnx: not installed; the export writes an ONNX graph (pip install -e '.[export]')")
        require_checkpoints(self.blend, self.start_checkpoint, self.reverse_checkpoint)
        self.blending.validate("blending")
        self.plant.check_memory(0.0, 0.0, "plant.dt")  # plant.dt and plant.max_memory_gb (no signals here)
        self.plant.loop(Sensors(), Controller())
        return self


def build(cfg: ExportConfig) -> tuple[StepSpec, dict[str, bytes]]:
    """The step and the four files' contents (nothing written)."""
    import onnx

    networks = load_networks(cfg.blend, cfg.start_checkpoint, cfg.reverse_checkpoint, cfg.plant.dt)
    kind = BLENDS[cfg.blend][0]
    provenance = {SLOT_NAMES[s]: {"path": n.path, "sha256": n.sha256} for s, n in networks.items()}
    spec = StepSpec(network_arrays(networks), cfg.blend, mbnn_compensator(kind, cfg.blending, cfg.plant),
                    cfg.plant.dt, provenance)
    files = {"lugre_mbnn.h": c_header(spec).encode(), "lugre_mbnn.c": c_source(spec).encode(),
             "lugre_mbnn.onnx": onnx_model(spec).SerializeToString()}
    onnx.checker.check_model(onnx.load_from_string(files["lugre_mbnn.onnx"]), full_check=True)
    q = spec.q
    M = len(spec.slots)
    info = {
        "format": "lugre_torch.export/1",
        "blend": cfg.blend, "compensator_kind": kind, "dt_s": spec.dt, "sample_rate_hz": 1.0 / spec.dt,
        "checkpoints": {SLOT_NAMES[s]: {"path": n.path, "sha256": n.sha256, "epoch": n.epoch}
                        for s, n in networks.items()},
        "networks": {SLOT_NAMES[s]: {
            "hidden": list(n.model.cfg.sizes()), "rows_computed": spec.hidden(s),
            "input_lead_samples": float(spec.arrays.lead[s]), "residual": bool(spec.arrays.prior[s, K.R_ON] > 0.5),
            "stribeck_prior": bool(spec.arrays.prior[s, K.R_STRIBECK] > 0.5), "sigma1_N_s_per_m": float(spec.arrays.sigma1[s]),
            "abs_input": bool(n.model.cfg.abs_input), "activation_c": [float(x) for x in spec.arrays.c[s]],
            "inputs": list(n.model.cfg.inputs),
        } for s, n in networks.items()},
        "blend_parameters": {"t1_s": q[K.Q_T1], "t2_s": q[K.Q_T2], "exit_velocity_m_s": q[K.Q_VEXIT],
                             "standstill_velocity_m_s": q[K.Q_VSTILL], "rearm_time_s": q[K.Q_REARM],
                             "blend_time_s": q[K.Q_BLEND], "estimate_limit_N": q[K.Q_CLIP],
                             "config": asdict(cfg.blending)},
        "c": {"files": ["lugre_mbnn.h", "lugre_mbnn.c"], "standard": "C99, <math.h> only",
              "state": "lugre_mbnn_state", "functions": ["void lugre_mbnn_init(lugre_mbnn_state *s)",
                                                          "void lugre_mbnn_reset(lugre_mbnn_state *s)",
                                                          _step_signature(spec)]},
        "onnx": {"file": "lugre_mbnn.onnx", "opset": ONNX_OPSET, "ir_version": ONNX_IR_VERSION, "dtype": "float64",
                 "inputs": {"v_meas": [1], **({"x_meas": [1]} if spec.needs_position else {}), "t": [1], "v_prev": [2],
                            "z": [M],
                            **({"blend_state": [3]} if cfg.blend == "state" else {})},
                 "outputs": {"force": [1], "v_prev_next": [2], "z_next": [M],
                             **({"blend_state_next": [3]} if cfg.blend == "state" else {}), "blend_weight": [1]}},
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
    print(f"exported blend={cfg.blend} ({nets} neurons; dt = {spec.dt:g} s): "
          f"{', '.join(FILES)} -> {out}")
    return info
