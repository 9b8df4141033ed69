"""Checkpoints of a trained MBNN (``checkpoint.pt``): save, load, rebuild the network.

A checkpoint is a dict with ``format == "lugre_torch.mbnn/1"``: the state_dict,
the optimizer state, the training history, the resolved config, the region,
the model config, the nominal friction and sample time the network was built
for, the sensor model (``nominal_sensor``) and the nominal plant (J, B) the
cost ran through.
"""
from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import torch

from ..errors import ConfigError
from ..files import atomic
from ..physics.params import LuGre, Stage
from .mbnn import LuGreMBNN, MBNNConfig

CHECKPOINT = "checkpoint.pt"
FORMAT = "lugre_torch.mbnn/1"


def load_checkpoint(path: Path, field_name: str = "checkpoint") -> dict:
    """Read a checkpoint written by ``save_checkpoint``; ConfigError naming ``field_name`` if it is not one."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{field_name}: no such file {str(path)!r}")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is the same user error
        raise ConfigError(f"{field_name}: {str(path)!r} is not a lugre_torch checkpoint ({type(exc).__name__})") from None
    if not isinstance(ck, dict) or ck.get("format") != FORMAT:
        raise ConfigError(f"{field_name}: {str(path)!r} is not a lugre_torch MBNN checkpoint")
    return ck


def model_from_checkpoint(ck: dict, field_name: str = "checkpoint") -> LuGreMBNN:
    """Rebuild the trained network stored in a checkpoint (a dict from ``load_checkpoint``)."""
    missing = [key for key in ("model", "nominal_friction", "dt", "region", "state_dict") if key not in ck]
    if missing:
        raise ConfigError(f"{field_name}: the checkpoint lacks {', '.join(missing)} (not written by lugre_torch's fit)")
    # checkpoints without model.input_lead were trained on v_meas itself
    try:
        mcfg = MBNNConfig(**{"input_lead": 0.0, **ck["model"]})
        model = LuGreMBNN(mcfg, LuGre(**ck["nominal_friction"]), ck["dt"], ck["region"] == "start")
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{field_name}: the checkpoint's model does not build ({str(exc).splitlines()[0]})") from None
    try:
        model.load_state_dict(ck["state_dict"])
    except RuntimeError as exc:
        raise ConfigError(f"{field_name}: weights do not match the model config ({str(exc).splitlines()[0]})") from None
    return model


def load_model(path: Path | str, field_name: str = "checkpoint") -> LuGreMBNN:
    """The trained network of a ``checkpoint.pt`` file."""
    return model_from_checkpoint(load_checkpoint(Path(path), field_name), field_name)


def save_checkpoint(path: Path, model: LuGreMBNN, opt, cfg_dict: dict, cfg, nominal: Stage, epoch: int,
                    history: dict, log: dict | None = None) -> None:
    """Write a checkpoint atomically (``files.atomic``): a kill never leaves a half-written one.

    ``cfg`` is the run's TrainConfig, ``nominal`` the nominal plant the cost ran through; ``log``
    what a recorded log's training adds (its force offset, file and sha256), stored under "log".
    """
    with atomic(path) as tmp:
        torch.save({
            "format": FORMAT, "region": cfg.region.name, "epoch": epoch,
            "state_dict": model.state_dict(), "optimizer": opt.state_dict(), "history": history,
            "config": cfg_dict, "model": asdict(cfg.model), "nominal_friction": asdict(cfg.plant.nominal.friction),
            "dt": cfg.plant.dt, "nominal_sensor": cfg.region.nominal_sensor,
            "nominal_plant": {"J": nominal.J, "B": nominal.B},
            "data": {"kind": cfg.data.kind, "name": cfg.data.name}, "objective": cfg.resolved_objective,
            **({"log": log} if log is not None else {}),
        }, tmp)
