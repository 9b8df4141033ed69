"""Structured configs shared by the scripts, and the entry-point plumbing.

Each script's Hydra config is merged onto a dataclass schema here, so a wrong
type or an out-of-range value fails before anything runs, with the field's
dotted name in a one-line message (``run_task``).
"""
from __future__ import annotations

import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from ..errors import ConfigError
from .memory import keep_freed_memory


def to_schema(cfg: DictConfig, schema: type) -> Any:
    """Merge a Hydra config onto its dataclass schema and validate it; raises ConfigError."""
    try:
        merged = OmegaConf.merge(OmegaConf.structured(schema), cfg)
        obj = OmegaConf.to_object(merged)
    except OmegaConfBaseException as exc:
        key = getattr(exc, "full_key", None) or "config"
        msg = str(exc).splitlines()[0]
        raise ConfigError(f"{key}: {msg}") from None
    validate = getattr(obj, "validate", None)
    if validate is not None:
        validate()
    return obj


def run_dir() -> Path:
    """The current Hydra run directory (the only place a script writes)."""
    from hydra.core.hydra_config import HydraConfig

    return Path(HydraConfig.get().runtime.output_dir)


def run_task(task: Callable[[Path], int | None]) -> int:
    """Run a script body in its Hydra run directory and turn bad input into one line.

    A ConfigError (bad field), a missing file or a NaN stop prints
    ``error: <message>`` to stderr, removes the run directory if the task
    wrote nothing of its own, and exits non-zero; no traceback.
    """
    out = run_dir()
    keep_freed_memory()  # torch's large tensors reuse freed memory instead of page-faulting (memory.py)
    try:
        code = task(out)
    except (ConfigError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        _remove_if_untouched(out)
        sys.exit(2)
    except KeyboardInterrupt:
        print("interrupted: the last checkpoint is kept; rerun with resume=true", file=sys.stderr)
        sys.exit(130)
    if code:
        sys.exit(code)
    return 0


def _remove_if_untouched(out: Path) -> None:
    """Delete a run directory that holds only Hydra's own bookkeeping."""
    own = [p for p in out.iterdir() if p.name != ".hydra" and p.suffix != ".log"] if out.exists() else []
    if not own:
        shutil.rmtree(out, ignore_errors=True)


def check_group_choices(config_dir: Path, argv: list[str] | None = None) -> None:
    """Fail in one line on an unknown config-group option (e.g. ``region=foo``) before Hydra composes.

    Hydra's own message spans many lines; this names the field and the choices.
    """
    argv = sys.argv[1:] if argv is None else argv
    for arg in argv:
        if "=" not in arg or arg.startswith(("hydra.", "+", "~")):
            continue
        key, value = arg.split("=", 1)
        group = config_dir / key
        if not group.is_dir():
            continue
        choices = sorted(p.stem for p in group.glob("*.yaml"))
        for v in value.split(","):
            if v not in choices:
                print(f"error: {key}: must be one of {', '.join(choices)} (got {v!r})", file=sys.stderr)
                sys.exit(2)
    from .sweep import check_launcher  # hydra/launcher and its n_jobs: groups from the plugins' ConfigStore

    check_launcher(argv, config_dir)


__all__ = ["to_schema", "run_task", "run_dir", "check_group_choices", "ConfigError"]
