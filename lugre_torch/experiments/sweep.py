"""Launcher choices of a sweep (``-m hydra/launcher=joblib|submitit_local|submitit_slurm``), checked up front.

The launchers come from the optional extra ``pip install -e ".[sweep]"``
(hydra-joblib-launcher, hydra-submitit-launcher): their config groups live in
Hydra's ConfigStore, not under ``configs/``, so ``check_group_choices`` cannot
see them; this does, and fails in one line on an unknown name or on
``hydra.launcher.n_jobs`` < 1 (joblib's own meaning of -1, "all cores", is its
default: leave n_jobs unset for one job per core).
"""
from __future__ import annotations

import sys
from pathlib import Path

LAUNCHER_GROUP = "hydra/launcher"
EXTRA_HINT = 'joblib and submitit_* need the sweep extra: pip install -e ".[sweep]"'


def launcher_choices(config_dir: Path | None = None) -> list[str]:
    """Every launcher Hydra can compose: the installed plugins' ConfigStore entries and configs/hydra/launcher/*.yaml."""
    from hydra.core.config_store import ConfigStore
    from hydra.core.plugins import Plugins

    Plugins.instance()  # imports every hydra_plugins.* module: their config.py registers the launcher configs
    import hydra.conf  # noqa: F401  (registers 'basic')

    names = {n.rsplit(".", 1)[0] for n in ConfigStore.instance().list(LAUNCHER_GROUP)}
    if config_dir is not None:
        names |= {p.stem for p in (config_dir / LAUNCHER_GROUP).glob("*.yaml")}
    return sorted(names)


def launcher_error(argv: list[str], config_dir: Path | None = None) -> str | None:
    """The one-line message for a bad launcher override in argv, or None."""
    for arg in argv:
        key, sep, value = arg.partition("=")
        key = key.removeprefix("override ")
        if not sep:
            continue
        if key == LAUNCHER_GROUP:
            choices = launcher_choices(config_dir)
            if value not in choices:
                hint = "" if {"joblib", "submitit_local"} <= set(choices) else f"; {EXTRA_HINT}"
                return f"{LAUNCHER_GROUP}: must be one of {', '.join(choices)} (got {value!r}){hint}"
        elif key == "hydra.launcher.n_jobs":
            try:
                n = int(value)
            except ValueError:
                n = None
            if n is None or n < 1:
                return (f"hydra.launcher.n_jobs: must be an integer >= 1 (parallel jobs; leave it unset for one per "
                        f"core) (got {value!r})")
    return None


def check_launcher(argv: list[str] | None = None, config_dir: Path | None = None) -> None:
    """Exit 2 with ``error: <field>: ...`` on an unknown launcher or n_jobs < 1, before Hydra composes."""
    msg = launcher_error(sys.argv[1:] if argv is None else argv, config_dir)
    if msg is not None:
        print(f"error: {msg}", file=sys.stderr)
        sys.exit(2)


__all__ = ["launcher_choices", "launcher_error", "check_launcher"]
