"""Structured configs shared by the scripts, and the entry-point plumbing.

Each script's Hydra config is merged onto a dataclass schema here, so a wrong
type or an out-of-range value fails before anything runs, with the field's
dotted name in a one-line message (``run_task``).
"""
from __future__ import annotations

import difflib
import os
import shutil
import sys
from pathlib import Path
from typing import Any, Callable

from hydra.experimental.callback import Callback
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

    In a sweep (``-m``) a failed job does not exit: it prints its line (``error: job N (overrides): ...``),
    leaves ``error.json`` in its job directory and returns, so the other jobs still run under every
    launcher; the parent reports the failed jobs and exits non-zero (``exit_if_jobs_failed``).
    """
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    from .sweep import clear_failed_job, record_failed_job

    out = run_dir()
    hc = HydraConfig.get()
    job = hc.job.name
    sweep = hc.mode == RunMode.MULTIRUN
    overrides = list(hc.overrides.task)
    label = f"job {hc.job.num} ({' '.join(overrides)}): " if sweep else ""
    keep_freed_memory()  # torch's large tensors reuse freed memory instead of page-faulting (memory.py)
    try:
        _refuse_a_finished_run(out)
    except _Refused as exc:  # before anything is written there (a sweep's job: its line, its marker)
        print(f"error: {label}{exc}", file=sys.stderr)
        if sweep:
            record_failed_job(out, hc.job.num, overrides, str(exc), 2)
            return 2
        _restore(out)  # Hydra's .hydra/ of the finished run, as it was (check_overrides refuses most of these first)
        sys.exit(2)
    clear_failed_job(out)
    stdout, sys.stdout = sys.stdout, _Tee(sys.stdout, out / f"{job}.log")  # <script>.log: what the run printed
    try:
        code = task(out)
    except (ConfigError, FileNotFoundError) as exc:
        print(f"error: {label}{exc}", file=sys.stderr)
        sys.stdout.log(f"error: {exc}\n")
        sys.stdout, _ = stdout, sys.stdout.close()
        if sweep:  # the other jobs still run; the parent exits 2 at the end (exit_if_jobs_failed)
            record_failed_job(out, hc.job.num, overrides, str(exc), 2)
            return 2
        if not _restore(out):  # a directory that was there before (resume=true refused): as it was
            _remove_if_untouched(out)
        sys.exit(2)
    except KeyboardInterrupt:
        hint = "the last checkpoint is kept; rerun with resume=true" if job == "train" else "nothing more is written"
        print(f"interrupted: {hint}", file=sys.stderr)
        sys.stdout, _ = stdout, sys.stdout.close()
        sys.exit(130)
    last_error = sys.stdout.last_error
    sys.stdout, _ = stdout, sys.stdout.close()
    if code:
        if sweep:  # e.g. a training that diverged (3): reported with its own error line, the sweep goes on
            record_failed_job(out, hc.job.num, overrides, last_error or f"exit status {code}", code)
            return code
        sys.exit(code)
    return 0


def exit_if_jobs_failed() -> None:
    """After a sweep: one line naming each failed job (its overrides and its error) and exit non-zero
    (2 for bad input, or the largest exit status of the failed jobs)."""
    from .sweep import FAILED_JOBS, sweep_failure_line

    if FAILED_JOBS:
        print(f"error: {sweep_failure_line(FAILED_JOBS)}", file=sys.stderr)
        sys.exit(max(int(j.get("code", 2)) for j in FAILED_JOBS) or 2)


class _Tee:
    """stdout that is also appended to the run's log file (Hydra's <script>.log), line-buffered."""

    def __init__(self, stream, path: Path):
        self.stream, self.file = stream, open(path, "a", buffering=1)
        self.last_error = ""  # the last 'error: ...' line the run printed (a sweep job's failure, e.g. exit 3)

    def write(self, text: str) -> int:
        if text.startswith("error: "):
            self.last_error = text[len("error: "):].splitlines()[0]
        self.stream.write(text)
        self.file.write(text)
        return len(text)

    def log(self, text: str) -> None:
        self.file.write(text)

    def flush(self) -> None:
        self.stream.flush()
        self.file.flush()

    def close(self) -> None:
        self.file.close()

    def __getattr__(self, name):  # isatty, encoding, fileno, ...: the terminal's
        return getattr(self.stream, name)


def _outputs(out: Path) -> list[str]:
    """The files of a run in ``out``: everything but Hydra's bookkeeping (.hydra/, <script>.log) and a failed
    sweep job's error.json."""
    from .sweep import JOB_ERROR

    return sorted(p.name for p in out.iterdir() if p.name not in (".hydra", JOB_ERROR) and p.suffix != ".log") \
        if out.exists() else []


def _refuse_a_finished_run(out: Path, overrides: list[str] | None = None, key: str = "hydra.run.dir") -> None:
    """A new run (not resume=true, not overwrite=true) into a directory that holds a run's outputs is refused:
    it would overwrite some of them and leave the others beside its own. Checked before Hydra starts
    (check_overrides: Hydra would rewrite the finished run's .hydra/), and again in the run (run_task)."""
    if overrides is None:
        from hydra.core.hydra_config import HydraConfig

        overrides = list(HydraConfig.get().overrides.task)
    given = {o.split("=", 1)[0].lstrip("+"): o.split("=", 1)[1].lower() for o in overrides if "=" in o}
    if given.get("resume") == "true" or given.get("overwrite") == "true":
        return
    found = _outputs(out)
    if found:
        raise _Refused(f"{key}: {str(out)!r} already holds a run's outputs ({', '.join(found[:4])}"
                       f"{', ...' if len(found) > 4 else ''}); pass another {key}, resume=true or overwrite=true")


_BEFORE: dict[str, Any] = {}  # the run directory as it was before Hydra wrote into it (KeepRunDir)


class KeepRunDir(Callback):
    """Hydra callback (``hydra.callbacks.keep_run_dir`` in every script's config): before a single run, note
    what its directory already holds (Hydra's .hydra/ files, the logs' sizes), so a run refused there (e.g.
    ``resume=true`` with a changed experiment) leaves it byte for byte as it was (``_restore``); Hydra
    rewrites .hydra/ before the script can check anything."""

    def on_run_start(self, config: Any, **kwargs: Any) -> None:
        _BEFORE.clear()
        out = Path(str(config.hydra.run.dir)).absolute()
        if not out.is_dir():
            return
        sub = out / str(config.hydra.output_subdir or ".hydra")
        _BEFORE.update(dir=out, sub=sub, sub_existed=sub.is_dir(),
                       files={p.name: p.read_bytes() for p in sub.iterdir() if p.is_file()} if sub.is_dir() else {},
                       logs={p.name: p.stat().st_size for p in out.glob("*.log")})


def _restore(out: Path) -> bool:
    """Put back a directory that existed before this run (KeepRunDir) as it was; False if it did not exist."""
    if _BEFORE.get("dir") != out.absolute():
        return False
    sub: Path = _BEFORE["sub"]
    if sub.is_dir():
        for p in sub.iterdir():
            if p.name not in _BEFORE["files"]:
                p.unlink()
        for name, data in _BEFORE["files"].items():
            (sub / name).write_bytes(data)
        if not _BEFORE["sub_existed"]:
            shutil.rmtree(sub, ignore_errors=True)
    for p in out.glob("*.log"):
        if p.name in _BEFORE["logs"]:
            os.truncate(p, _BEFORE["logs"][p.name])
        else:
            p.unlink()
    return True


class _Refused(ConfigError):
    """Bad input about the run directory itself: nothing of it is removed."""


def _remove_if_untouched(out: Path) -> None:
    """Delete a run directory that holds only Hydra's own bookkeeping, and the parents it leaves empty
    (``outputs/<script>/``, ``outputs/``) below the working directory."""
    if _outputs(out):
        return
    shutil.rmtree(out, ignore_errors=True)
    cwd = Path.cwd().resolve()
    parent = out.resolve().parent
    while parent != cwd and cwd in parent.parents:
        try:
            parent.rmdir()  # only if empty
        except OSError:
            break
        parent = parent.parent


def group_options(config_dir: Path, group: str, search: list[Path] = ()) -> list[str] | None:
    """The options of a config group: its YAML files under ``config_dir`` (and the ``search`` directories,
    ``hydra.searchpath``) and its ConfigStore entries (``cli.store``); None if there is no such group."""
    from hydra.core.config_store import ConfigStore

    names, found = set(), False
    for folder in [config_dir / group] + [d / group for d in search]:
        if folder.is_dir():
            names |= {p.stem for p in folder.glob("*.yaml")}
            found = True
    node = ConfigStore.instance().repo
    for part in group.split("/"):
        node = node.get(part) if isinstance(node, dict) else None
    if isinstance(node, dict):
        names |= {name.removesuffix(".yaml") for name, entry in node.items() if not isinstance(entry, dict)}
    return sorted(names) if names or found else None


def search_path(argv: list[str]) -> list[Path]:
    """The directories of a ``hydra.searchpath=[file://DIR, ...]`` override (where Hydra also looks for configs:
    a plant file of one's own, ``DIR/plant/<name>.yaml``); ``pkg://`` entries are left to Hydra."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    dirs = []
    for arg in argv:
        if not arg.lstrip("+").startswith("hydra.searchpath="):
            continue
        try:
            value = OverridesParser.create().parse_override(arg.lstrip("+")).value()
        except Exception:  # noqa: BLE001 - a malformed override is reported by Hydra's parse (check_overrides)
            continue
        for entry in value if isinstance(value, list) else [value]:
            entry = str(entry)
            if entry.startswith("file://"):
                dirs.append(Path(entry[len("file://"):]))
            elif "://" not in entry:
                dirs.append(Path(entry))
    return dirs


def check_group_choices(config_dir: Path, argv: list[str] | None = None) -> None:
    """Fail in one line on an unknown config-group option (e.g. ``region=foo``) before Hydra composes.

    Hydra's own message spans many lines; this names the field and the choices (the group's files, in
    ``config_dir`` and the ``hydra.searchpath`` directories, and its ConfigStore entries).
    """
    from . import store  # noqa: F401 - the groups the schemas provide

    argv = sys.argv[1:] if argv is None else argv
    search = search_path(argv)
    for arg in argv:
        if "=" not in arg or arg.startswith(("hydra.", "hydra/", "+", "~")):
            continue
        key, value = arg.split("=", 1)
        choices = group_options(config_dir, key.split("@", 1)[0], search)  # region@start_region: group region
        if choices is None:
            continue
        for v in value.split(","):
            if v not in choices:
                print(f"error: {key}: must be one of {', '.join(choices)} (got {v!r})", file=sys.stderr)
                sys.exit(2)
    from .sweep import check_launcher  # hydra/launcher and its n_jobs: groups from the plugins' ConfigStore

    check_launcher(argv, config_dir)


def _overrides(argv: list[str]) -> list[str]:
    """The command line's config overrides (not Hydra's flags, nor hydra.* settings)."""
    return [a for a in argv if "=" in a and not a.startswith(("-", "hydra.", "hydra/"))]


# keys that moved: a command line that still uses one gets a line naming the new key
RENAMED = {"plant.tolerance": "plant.integrator.tolerance", "plant.substeps": "plant.integrator.substeps",
           "phase.offsets_blu": "phase.count", "phase.enabled": "phase.count", "phase.compensators": "phase.count",
           "selection.offsets_blu": "phase.count",
           # export.py and simulate.py: the blend's name and parameters are one family, blend.* (as compensate.py's)
           "blending": "blend", "blending.t1": "blend.t1", "blending.t2": "blend.t2",
           "blending.exit_velocity": "blend.exit_velocity", "blending.standstill_velocity": "blend.standstill_velocity",
           "blending.rearm_time": "blend.rearm_time", "blending.blend_time": "blend.blend_time",
           "blending.estimate_limit_fs": "blend.estimate_limit_fs"}


def _one_line(exc: BaseException, script: str, known: list[str]) -> str:
    """Hydra's multi-line composition error as ``<key>: <what is wrong>``."""
    cause = exc.__cause__ or exc
    if cause is exc and isinstance(exc.__context__, OmegaConfBaseException):  # a bad key or value in a config file
        cause = exc.__context__
    key = getattr(cause, "full_key", None) or ""
    text = str(cause).splitlines()[0] if str(cause) else type(cause).__name__
    head = str(exc).splitlines()[0] if str(exc) else ""
    if head.startswith("In '") and key and cause is not exc:  # e.g. In 'region/mine': a key of that file
        where = head.split("'")[1]
        if type(cause).__name__ in ("ConfigKeyError", "ConfigAttributeError"):
            near = difflib.get_close_matches(key, known, n=3)
            hint = f"; did you mean {', '.join(near)}?" if near else ""
            return f"{key}: not a setting of {script} (in {where}.yaml{hint})"
        return f"{key}: {text} (in {where}.yaml)"
    if head.startswith("Could not override '") or "not in struct" in text:
        key = head.split("'")[1] if head.startswith("Could not override '") else key
        if key in RENAMED:
            return f"{key}: no longer a setting; use {RENAMED[key]}"
        near = difflib.get_close_matches(key, known, n=3)
        hint = f" (did you mean {', '.join(near)}?)" if near else ""
        return f"{key}: not a setting of {script}{hint}"
    if key and "is not a ListConfig, list or tuple" in text:  # a scalar where the schema has a list
        return f"{key}: must be a list, written [a, b, ...] (got {getattr(cause, 'value', None)!r})"
    return f"{key or 'config'}: {text}"


def check_overrides(config_dir: Path, config_name: str, argv: list[str] | None = None) -> None:
    """Fail in one line, before Hydra starts the run, on an override that cannot compose.

    An unknown group option (``region=foo``), an unknown key (``foo=1``) or a value of the wrong
    type (``batch=abc``) prints ``error: <key>: ...`` and exits 2 (Hydra's own message spans many
    lines). A sweep (``-m model.hidden=5,10``) is checked value by value.
    """
    from hydra import compose, initialize_config_dir
    from hydra.core.override_parser.overrides_parser import OverridesParser

    argv = sys.argv[1:] if argv is None else argv
    check_group_choices(config_dir, argv)
    script = f"{config_name}.py"
    try:
        parsed = OverridesParser.create().parse_overrides(_overrides(argv))
    except Exception as exc:  # noqa: BLE001 - a malformed override is the same user error
        print(f"error: {str(exc).splitlines()[0]}", file=sys.stderr)
        sys.exit(2)
    base, sweeps = [], []
    for o in parsed:
        if o.is_sweep_override():
            values = list(o.sweep_string_iterator())
            base.append(f"{o.get_key_element()}={values[0]}")
            sweeps.append((len(base) - 1, o.get_key_element(), values[1:]))
        else:
            base.append(o.input_line)
    variants = [base] + [base[:i] + [f"{key}={v}"] + base[i + 1:] for i, key, values in sweeps for v in values]
    # where Hydra also looks for configs (a group file of one's own): every composition here looks there too
    search = [a for a in argv if a.lstrip("+").startswith("hydra.searchpath=")]
    variants = [v + search for v in variants]
    given = _hydra_dir_overrides(argv)
    with initialize_config_dir(config_dir=str(config_dir), version_base="1.3", job_name=config_name):
        known: list[str] = []
        composed = None  # the first variant with Hydra's own config: _check_output_dir reads its run directory
        for n, overrides in enumerate(variants):
            try:
                if n == 0:
                    composed = _compose_with_hydra(config_name, overrides + given)
                cfg = composed if n == 0 and composed is not None else compose(config_name=config_name,
                                                                                 overrides=overrides)
                known = known or _keys(cfg)
                _check_booleans(cfg, overrides)
            except Exception as exc:  # noqa: BLE001 - every composition error is bad input here
                if not known:
                    try:
                        known = _keys(compose(config_name=config_name, overrides=search))
                    except Exception:  # noqa: BLE001
                        known = []
                print(f"error: {_one_line(exc, script, known)}", file=sys.stderr)
                sys.exit(2)
        _check_additions(config_dir, config_name, base + search, script)
        jobs = 1
        for _, _, values in sweeps:
            jobs *= len(values) + 1
        _check_output_dir(config_name, base + search, argv, jobs, composed)


def _compose_with_hydra(config_name: str, overrides: list[str]):
    """The config with Hydra's own (its run directory), or None where that fails (a bad hydra.* setting is Hydra's
    to report; a bad override is reported by the plain composition that follows)."""
    from hydra import compose

    try:
        return compose(config_name=config_name, overrides=overrides, return_hydra_config=True)
    except Exception:  # noqa: BLE001
        return None


def _check_additions(config_dir: Path, config_name: str, overrides: list[str], script: str) -> None:
    """``+key=value`` (or ``++``) that adds a key the script does not have: one line, exit 2 (Hydra would add
    it and the script would ignore it). A group of the script's own defaults list (``+experiment=...``) is fine."""
    from hydra import compose

    added = [o for o in overrides if o.startswith("+") and "=" in o and not o.lstrip("+").startswith("hydra.")]
    if not added:
        return
    known = set(_keys(compose(config_name=config_name, overrides=[o for o in overrides if not o.startswith("+")])))
    defaults = OmegaConf.load(config_dir / f"{config_name}.yaml").get("defaults", [])
    groups = {str(next(iter(d))) for d in defaults if OmegaConf.is_dict(d)}
    for o in added:
        key = o.lstrip("+").split("=", 1)[0]
        if key not in known and key not in groups:
            near = difflib.get_close_matches(key, sorted(known), n=3)
            hint = f" (did you mean {', '.join(near)}?)" if near else ""
            print(f"error: {key}: not a setting of {script}{hint}", file=sys.stderr)
            sys.exit(2)


def _multirun(argv: list[str]) -> bool:
    return any(a in ("-m", "--multirun") or a.replace(" ", "").lower() == "hydra.mode=multirun" for a in argv)


def _hydra_dir_overrides(argv: list[str]) -> list[str]:
    """The command line's settings of Hydra's run, sweep and job directories."""
    return [a for a in argv if a.startswith(("hydra.run.", "hydra.sweep.", "hydra.job."))]


def _check_output_dir(config_name: str, overrides: list[str], argv: list[str], jobs: int = 1,
                      composed=None) -> None:
    """One line and exit 2, before Hydra makes anything, when the run directory (``hydra.sweep.dir`` for a
    sweep) cannot be made or written (Hydra's own failure there is a traceback), or when it (a job directory
    ``<sweep dir>/<n>`` of the ``jobs`` of a sweep) holds a finished run and neither resume=true nor
    overwrite=true is given (Hydra would rewrite that run's .hydra/ before the run could refuse). ``composed``:
    the config of ``overrides`` and the directory settings with Hydra's own (composed here when None)."""
    from hydra import compose

    key = "hydra.sweep.dir" if _multirun(argv) else "hydra.run.dir"
    try:  # the directory as Hydra will resolve it (${now:...}, ${region.name}, ...)
        cfg = composed if composed is not None else compose(
            config_name=config_name, overrides=overrides + _hydra_dir_overrides(argv), return_hydra_config=True)
        path = Path(str(OmegaConf.select(cfg, key))).absolute()
    except Exception:  # noqa: BLE001 - a composition error is reported by the checks that follow
        return
    why = unwritable(path)
    if why:
        print(f"error: {key}: {str(path)!r} is not writable ({why}); pass another {key}", file=sys.stderr)
        sys.exit(2)
    if key == "hydra.run.dir":
        dirs = [path]
    elif OmegaConf.to_container(cfg.hydra.sweep, resolve=False).get("subdir") == "${hydra.job.num}":
        dirs = [path / str(n) for n in range(jobs)]
    else:  # another job-directory pattern: run_task refuses each job (after Hydra wrote its .hydra/)
        dirs = []
    for d in dirs:
        try:
            _refuse_a_finished_run(d, overrides, key)
        except _Refused as exc:
            print(f"error: {exc}", file=sys.stderr)
            sys.exit(2)


def unwritable(path: Path) -> str | None:
    """Why a directory cannot be made at ``path`` and written into (None if it can): a directory is made and
    removed again in its nearest existing ancestor, which also catches what ``os.access`` misses (root on a
    read-only or pseudo file system such as /proc)."""
    import tempfile

    probe = path
    try:
        while not probe.exists() and probe != probe.parent:
            probe = probe.parent
        if not probe.is_dir():
            return f"{str(probe)!r} is not a directory"
        os.rmdir(tempfile.mkdtemp(prefix=".write_probe.", dir=probe))
    except OSError as exc:
        return f"{str(probe)!r}: {exc.strerror or exc}"
    return None


def _check_booleans(cfg, overrides: list[str]) -> None:
    """A boolean setting takes only true or false (OmegaConf would also read 2 or -1 as true)."""
    for override in overrides:
        key, value = override.lstrip("+~").split("=", 1)
        if isinstance(OmegaConf.select(cfg, key, default=None), bool) and value.strip().lower() not in ("true", "false"):
            print(f"error: {key}: must be true or false (got {value!r})", file=sys.stderr)
            sys.exit(2)


def _keys(cfg) -> list[str]:
    """Every dotted key of a composed config (for 'did you mean')."""
    out = []

    def walk(node, prefix):
        for k in node:
            if k == "hydra":
                continue
            path = f"{prefix}{k}"
            out.append(path)
            child = node[k]
            if OmegaConf.is_dict(child):
                walk(child, path + ".")

    walk(cfg, "")
    return out


__all__ = ["to_schema", "run_task", "run_dir", "check_group_choices", "check_overrides", "exit_if_jobs_failed",
           "ConfigError"]
