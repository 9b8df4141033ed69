"""Launcher choices of a sweep (``-m hydra/launcher=joblib|submitit_local|submitit_slurm``), checked up front.

The launchers come from the optional extra ``pip install -e ".[sweep]"``
(hydra-joblib-launcher, hydra-submitit-launcher): their config groups live in
Hydra's ConfigStore, not under ``configs/``, so ``check_group_choices`` cannot
see them; this does, and fails in one line on an unknown name or on
``hydra.launcher.n_jobs`` < 1 (joblib's own meaning of -1, "all cores", is its
default: leave n_jobs unset for one job per core).

Failed jobs, under every launcher: a job refused for bad input (or stopped with a non-zero status) writes
``error.json`` into its own job directory (``record_failed_job``); after the sweep, the parent process's Hydra
callback ``FailedJobs`` (``hydra.callbacks.failed_jobs`` in every script's config) reads the markers this
sweep wrote and ``config.exit_if_jobs_failed`` prints one line naming each failed job and exits non-zero.
The joblib and submitit launchers run the jobs in other processes, so the parent learns of a failure only
through the job's directory (Hydra's JobReturn carries no status for a job that returned normally).
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback

from ..files import JOB_ERROR  # a failed job's marker, in its own job directory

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


FAILED_JOBS: list[dict] = []  # the failed jobs of this process's sweep, filled by FailedJobs.on_multirun_end


def record_failed_job(out: Path, job: int, overrides: list[str], error: str, code: int) -> None:
    """Write ``out/error.json``: the job number, its overrides, its one-line error and exit status."""
    from ..files import write_text

    write_text(out / JOB_ERROR, json.dumps({"job": job, "overrides": list(overrides), "error": error,
                                            "code": int(code)}) + "\n")


def clear_failed_job(out: Path) -> None:
    """A job starting again in its directory drops the marker of an earlier failure there."""
    (out / JOB_ERROR).unlink(missing_ok=True)


def failed_jobs(sweep_dir: Path, since: float = 0.0) -> list[dict]:
    """The markers under ``sweep_dir`` written at or after ``since`` (a sweep into a reused directory does
    not report an older sweep's failures), in job order."""
    found = []
    for marker in Path(sweep_dir).rglob(JOB_ERROR):
        try:
            if marker.stat().st_mtime < since or not (marker.parent / ".hydra").is_dir():
                continue
            found.append(json.loads(marker.read_text()))
        except (OSError, ValueError):
            continue
    return sorted(found, key=lambda j: j.get("job", 0))


class FailedJobs(Callback):
    """Hydra callback: after a sweep, collect its failed jobs' markers into FAILED_JOBS (the parent process)."""

    def __init__(self) -> None:
        self.start = time.time()

    def on_multirun_start(self, config: Any, **kwargs: Any) -> None:
        self.start = time.time() - 2.0  # the file system's time stamps may be coarser than the clock

    def on_multirun_end(self, config: Any, **kwargs: Any) -> None:
        FAILED_JOBS.extend(failed_jobs(Path(str(config.hydra.sweep.dir)), self.start))


def sweep_failure_line(jobs: list[dict]) -> str:
    """``sweep: N job(s) failed: job K (overrides): <error>; ...`` (one line)."""
    parts = [f"job {j.get('job')} ({' '.join(j.get('overrides', []))}): {j.get('error')}" for j in jobs]
    return f"sweep: {len(jobs)} job(s) failed: " + "; ".join(parts)


__all__ = ["launcher_choices", "launcher_error", "check_launcher", "record_failed_job", "clear_failed_job",
           "failed_jobs", "FailedJobs", "FAILED_JOBS", "JOB_ERROR", "sweep_failure_line"]
