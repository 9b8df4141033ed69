"""Recorded logs (Hydra group ``data``): loading, checks, velocity estimate, split, windows, Records.

``DataConfig`` describes one log: the file (.mat via ``scipy.io.loadmat``, .npz, .csv with a header
row; format from the suffix), which variable holds each signal and in which unit (converted to SI on
load), the record's controller (enough to re-run it in closed loop, ``physics.record_loop``), how the
learner's velocity is estimated, and the split. ``kind: simulated`` is the default and means no file:
the region's commands are recorded on the simulated plant (``records.record``).

The learner's velocity (``velocity: zero_phase``, the benchmark's convention): the encoder position
low-passed by a 4th-order Butterworth filter forward and back (``scipy.signal.filtfilt``, zero phase)
at ``velocity_cutoff_hz``, then central differences; the acceleration is the central difference of
that velocity. ``velocity_estimate: controller`` uses what the EMPS controller saw instead (the
backward difference of the 2-tap average), ``recorded`` the log's own velocity variable (data.velocity).

The applied force is ``force`` (the log's force variable), or drive_gain x drive plus
disturbance_scale x disturbance; with ``disturbance_in_drive`` the recorded drive already holds the
disturbance (the drive then is what the axis got: controller output + disturbance / drive_gain), so
the force is drive_gain x drive alone. Either way ``Log.disturbance`` is the known disturbance in N,
which a re-run adds to its own controller's output (``physics.record_loop``).
``drive_disturbance_share`` tells the two kinds of log apart.

Split: the last ``heldout_fraction`` of the record is held out (never in a fit); the training span is
cut into windows of ``segment_s`` (the batch); the last ``validation_fraction`` of the training span's
windows is the validation part on which selection rules run.

A log is checked before it is used, each failure a ConfigError naming the field: its size against
``max_memory_gb`` before it is read (``log_samples``), then lengths, finiteness, a uniform increasing
time, enough samples for the zero-phase filter (``min_filter_samples``), a position that moves.
"""
from __future__ import annotations

import csv
import hashlib
import math
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np
import torch

from ..errors import ConfigError, require
from .records import Records

ROOT = Path(__file__).resolve().parents[2]  # the project root: relative data paths resolve against it

# SI factor of each unit a log may use
UNITS = {
    "time": {"s": 1.0, "ms": 1e-3},
    "position": {"m": 1.0, "mm": 1e-3, "um": 1e-6},
    "velocity": {"m/s": 1.0, "mm/s": 1e-3},
    "force": {"N": 1.0, "kN": 1e3},
}
CONTROLLERS = ("emps_cascade", "none")
FILTER_ORDER = 4  # the zero-phase velocity's Butterworth order (the EMPS benchmark's)
# bytes a loaded log costs per sample beyond its file's columns (8 B each as float64): the derived signals
# (t, q, v, a, force, drive, reference, disturbance), the filters' work arrays, the windows and the training
# step's activations over them (fit.py's figure for simulated records)
LOG_BYTES_PER_SAMPLE = 1024


@dataclass
class RecordController:
    """The record's controller, to re-run the record in closed loop (``physics.record_loop``).

    ``emps_cascade`` (EMPS): vir[k] = kv (kp (qg[k] - qm[k]) - dq[k]), dq[k] = (qa[k] - qa[k-1]) / dt the
    backward difference of the 2-tap average qa[k] = (qm[k] + qm[k-1]) / 2, no computation delay, vir
    saturated at +-saturation, force = drive_gain * vir. kp (1/s) and kv (drive unit per m/s) are a
    number or the name of the file's variable that holds it. ``none``: the log cannot be re-run.
    """

    kind: str = "emps_cascade"
    kp: str = "kp"
    kv: str = "kv"
    saturation: float = 10.0  # drive units (V)


@dataclass
class DataConfig:
    """One data source (Hydra group ``data``); SI inside, units named per signal."""

    kind: str = "simulated"  # simulated | file
    name: str = "simulated"
    path: str = ""  # relative paths resolve against the project root
    time: str = "t"
    time_unit: str = "s"
    position: str = ""  # encoder position variable ("" if the log has velocity only)
    position_unit: str = "m"
    velocity: str = ""  # a recorded velocity (used when there is no position)
    velocity_unit: str = "m/s"
    force: str = ""  # the applied force; or drive * drive_gain
    force_unit: str = "N"
    drive: str = ""
    drive_gain: str = "1.0"  # force unit per drive unit: a number or a variable name (EMPS: gtau)
    reference: str = ""  # the controller's reference
    reference_kind: str = "position"  # position | velocity
    disturbance: str = ""  # a known disturbance added to the controller's output ("" none)
    disturbance_scale: float = 1.0  # N per disturbance unit
    # true: the recorded drive already contains the disturbance (the drive is what the axis got), so the
    # applied force is drive_gain x drive and the disturbance is not added again; it is still the known
    # disturbance a re-run adds to its controller's output. false: force = drive_gain x drive + scale x d
    disturbance_in_drive: bool = False
    controller: RecordController = field(default_factory=RecordController)
    velocity_estimate: str = "zero_phase"  # zero_phase | controller | recorded (data.velocity)
    velocity_cutoff_hz: float = 100.0  # Butterworth cut-off of the zero-phase estimate
    split: str = "heldout"  # heldout: the last heldout_fraction is held out | all: score the whole file
    heldout_fraction: float = 0.2
    validation_fraction: float = 0.2  # of the training span's windows, for selection rules
    segment_s: float = 1.0  # s per training window
    # s of record before each window over which the friction model's state runs but no cost is counted
    # (Records.start): a window that starts mid-motion or at a reversal then has its bristle state
    warmup_s: float = 0.1
    # model settings to choose from on this log, each a dict of model.* fields over the run's model config
    # ({} is the model config itself): scripts/train.py trains each and keeps the one with the lowest
    # closed-loop cost on the validation part (experiments/train.py, ``train_candidates``); []: the model
    # config alone
    model_candidates: list[dict[str, Any]] = field(default_factory=list)
    # blocked cross-validation: K >= 2 cuts the training span into K contiguous folds; each fold is the validation
    # part once (the record's closed loop re-run over its windows), the model trained on the other folds' windows;
    # every choice (the plant's J, B, the candidate, its epoch) is made on the mean over the folds, the simpler
    # setting kept unless another is better by more than the 95 % interval of the paired per-window difference,
    # and the chosen setting is retrained on the whole training span (experiments/train.py, FOLD_RULE). 0: the
    # validation part (validation_fraction) alone (configs/data/emps.yaml sets 3)
    folds: int = 0
    # regularisation toward the reference model where the record has no data (log_training.anchor_records): this
    # many sets of three synthetic windows (faster than the training span's peak speed each way, and a long
    # standstill) join the training windows, their force the prior LuGre of the reference model's Coulomb level;
    # 0: none. A candidate may set it ({anchors: 1}), so the folds decide
    anchors: int = 0
    # a residual MBNN's correction holds up to this multiple of the training span's peak speed |v|max and fades
    # (a half cosine in |v|) to the identified LuGre prior by twice it (mbnn.correction_weight): where the record
    # has no data the model is that LuGre, whose friction stays at its Coulomb level. 0: the correction at every speed
    correction_span: float = 1.0
    # a residual MBNN's varphi correction is off below this many encoder counts per sample (the log's smallest
    # position step over dt) and full from twice it on (mbnn.rest_weight): below it the record cannot tell motion
    # from rest, and at rest the model's bristle state then holds as LuGre's does; such a network's varphi is also
    # kept at or below 1, eq 16's upper bound. 0: neither (the correction at every speed, no upper clip)
    rest_counts: float = 1.0
    # GiB the log may take once loaded (its samples x (8 B per file column + LOG_BYTES_PER_SAMPLE x
    # max(1, folds - 1)): the folds train at once), checked from the file's header or size before it is read;
    # null: half of this machine's memory
    max_memory_gb: Optional[float] = None

    @property
    def is_file(self) -> bool:
        return self.kind == "file"

    def resolved_path(self) -> Path:
        """An absolute path as it is; a relative one against the working directory where the file is there,
        else against the project root (so configs/data/emps.yaml's ../shared/... holds from anywhere)."""
        p = Path(self.path).expanduser()
        if p.is_absolute():
            return p
        here = Path.cwd() / p
        return here.resolve() if here.is_file() else (ROOT / p).resolve()

    def validate(self, path: str = "data") -> "DataConfig":
        require(self.kind in ("simulated", "file"), f"{path}.kind", "one of 'simulated', 'file'", self.kind)
        if not self.is_file:
            return self
        require(bool(self.path), f"{path}.path", "a file path", self.path)
        require(Path(self.path).suffix.lower() in (".mat", ".npz", ".csv"), f"{path}.path",
                "a .mat, .npz or .csv file", self.path)
        for key in ("time", "position", "velocity", "force"):
            unit = getattr(self, f"{key}_unit")
            require(unit in UNITS[key], f"{path}.{key}_unit", "one of " + ", ".join(UNITS[key]), unit)
        require(bool(self.time), f"{path}.time", "the name of the time variable", self.time)
        require(bool(self.position or self.velocity), f"{path}.position",
                "the name of a position variable (or data.velocity)", self.position)
        require(bool(self.force or self.drive), f"{path}.force", "the name of a force variable (or data.drive)",
                self.force)
        require(self.reference_kind in ("position", "velocity"), f"{path}.reference_kind",
                "one of 'position', 'velocity'", self.reference_kind)
        require(math.isfinite(self.disturbance_scale), f"{path}.disturbance_scale", "a finite number",
                self.disturbance_scale)
        if self.disturbance_in_drive:
            require(bool(self.drive), f"{path}.disturbance_in_drive",
                    "false for a log without data.drive (a force variable is the applied force as it is)", True)
            require(bool(self.disturbance), f"{path}.disturbance",
                    "the name of the disturbance variable with data.disturbance_in_drive=true", self.disturbance)
        require(self.max_memory_gb is None or (math.isfinite(self.max_memory_gb) and self.max_memory_gb > 0),
                f"{path}.max_memory_gb", "> 0 GiB or null", self.max_memory_gb)
        require(self.controller.kind in CONTROLLERS, f"{path}.controller.kind", "one of " + ", ".join(CONTROLLERS),
                self.controller.kind)
        require(self.controller.saturation > 0, f"{path}.controller.saturation", "> 0", self.controller.saturation)
        for key, value in (("drive_gain", self.drive_gain), ("controller.kp", self.controller.kp),
                           ("controller.kv", self.controller.kv)):
            require(_finite_or_name(value), f"{path}.{key}", "a finite number or the name of the file's variable",
                    value)
        require(self.velocity_estimate in ("zero_phase", "controller", "recorded"), f"{path}.velocity_estimate",
                "one of 'zero_phase', 'controller', 'recorded'", self.velocity_estimate)
        require(self.velocity_estimate != "recorded" or bool(self.velocity), f"{path}.velocity",
                "the name of the velocity variable with velocity_estimate=recorded", self.velocity)
        require(math.isfinite(self.velocity_cutoff_hz) and self.velocity_cutoff_hz > 0, f"{path}.velocity_cutoff_hz",
                "> 0 Hz", self.velocity_cutoff_hz)
        require(self.split in ("heldout", "all"), f"{path}.split", "one of 'heldout', 'all'", self.split)
        require(0 < self.heldout_fraction < 1, f"{path}.heldout_fraction", "in (0, 1)", self.heldout_fraction)
        require(0 <= self.validation_fraction < 1, f"{path}.validation_fraction", "in [0, 1)",
                self.validation_fraction)
        require(math.isfinite(self.segment_s) and self.segment_s > 0, f"{path}.segment_s", "> 0 s", self.segment_s)
        require(math.isfinite(self.warmup_s) and self.warmup_s >= 0, f"{path}.warmup_s", ">= 0 s", self.warmup_s)
        for i, cand in enumerate(self.model_candidates):
            require(isinstance(cand, dict), f"{path}.model_candidates[{i}]", "a mapping of model fields", cand)
        require(isinstance(self.folds, int) and not isinstance(self.folds, bool) and (self.folds == 0 or self.folds >= 2),
                f"{path}.folds", "0 (the validation part alone) or an integer >= 2", self.folds)
        require(isinstance(self.anchors, int) and not isinstance(self.anchors, bool) and self.anchors >= 0,
                f"{path}.anchors", "an integer >= 0", self.anchors)
        require(isinstance(self.correction_span, (int, float)) and not isinstance(self.correction_span, bool)
                and math.isfinite(self.correction_span) and self.correction_span >= 0,
                f"{path}.correction_span", "a number >= 0 (a multiple of the training span's peak speed; 0: none)",
                self.correction_span)
        require(isinstance(self.rest_counts, (int, float)) and not isinstance(self.rest_counts, bool)
                and math.isfinite(self.rest_counts) and self.rest_counts >= 0,
                f"{path}.rest_counts", "a number >= 0 (encoder counts per sample; 0: none)", self.rest_counts)
        return self


@dataclass
class Log:
    """One recorded log in SI units, float64 arrays of length N."""

    path: str
    sha256: str
    t: np.ndarray  # s
    q: np.ndarray  # m, encoder position
    v: np.ndarray  # m/s, the learner's velocity
    a: np.ndarray  # m/s^2, its central difference
    force: np.ndarray  # N, the total applied force (disturbance included)
    drive: np.ndarray | None  # drive units (the controller's output), None if the log has a force only
    drive_gain: float  # N per drive unit
    reference: np.ndarray | None  # m (or m/s for a velocity reference)
    disturbance: np.ndarray  # N, the known disturbance (zeros if none)
    gains: dict  # the controller's gains (kp, kv, saturation)
    controller: str
    reference_kind: str

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0])

    @property
    def n(self) -> int:
        return self.t.shape[0]

    def span(self, k0: int, k1: int) -> "Log":
        """Samples [k0, k1) as a Log (arrays are views)."""
        cut = lambda x: None if x is None else x[k0:k1]  # noqa: E731
        return Log(self.path, self.sha256, self.t[k0:k1], self.q[k0:k1], self.v[k0:k1], self.a[k0:k1],
                   self.force[k0:k1], cut(self.drive), self.drive_gain, cut(self.reference),
                   self.disturbance[k0:k1], self.gains, self.controller, self.reference_kind)


def log_samples(path: Path) -> tuple[int, int]:
    """(samples, columns) of a log file, read from its headers without loading its data.

    samples: the longest variable's length (.mat: ``scipy.io.whosmat``; .npz: each member's .npy header);
    .csv: the rows, estimated from the file's size over the mean length of its first 100 data lines.
    """
    suffix = path.suffix.lower()
    if suffix == ".mat":
        from scipy.io import whosmat

        shapes = [shape for _, shape, _ in whosmat(str(path))]
    elif suffix == ".npz":
        shapes = []
        with zipfile.ZipFile(path) as zf:
            for name in zf.namelist():
                if not name.endswith(".npy"):
                    continue
                with zf.open(name) as fh:
                    version = np.lib.format.read_magic(fh)
                    read = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                            else np.lib.format.read_array_header_2_0)
                    shapes.append(read(fh)[0])
    else:
        with path.open("rb") as fh:
            header = fh.readline()
            lines = [fh.readline() for _ in range(100)]
        lines = [x for x in lines if x.strip()]
        columns = len(next(csv.reader([header.decode("utf-8", "replace")]), [])) or 1
        if not lines:
            return 0, columns
        mean = sum(map(len, lines)) / len(lines)
        return int(math.ceil((path.stat().st_size - len(header)) / mean)), columns
    sizes = [int(np.prod(shape)) for shape in shapes]
    return max(sizes, default=0), max(1, sum(1 for n in sizes if n > 1))


def memory_budget_gb(max_memory_gb: float | None) -> float:
    """max_memory_gb, or half of this machine's physical memory (GiB)."""
    return max_memory_gb or 0.5 * os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2 ** 30


def check_log_size(path: Path, max_memory_gb: float | None, field_name: str = "data.path", trainings: int = 1) -> None:
    """Refuse, before it is read, a log whose samples x (8 B per column + trainings x LOG_BYTES_PER_SAMPLE) exceed
    the budget. trainings: how many trainings over the whole span's windows are held at once (data.folds = K >= 2:
    K - 1, the K folds train in lockstep, each on (K - 1) / K of the span)."""
    try:
        samples, columns = log_samples(path)
    except Exception as exc:  # noqa: BLE001 - a header that cannot be parsed is an unreadable file
        raise ConfigError(f"{field_name}: {str(path)!r} could not be read as {path.suffix.lower()} "
                          f"({type(exc).__name__})") from None
    need = samples * (8 * columns + trainings * LOG_BYTES_PER_SAMPLE) / 2 ** 30
    budget = memory_budget_gb(max_memory_gb)
    folds = f", with the {trainings + 1} folds' trainings held at once" if trainings > 1 else ""
    require(need <= budget, field_name, f"a log that fits the memory budget: {path.name} holds {samples:.3g} samples "
            f"x {columns} variables, ~{need:.3g} GiB once loaded{folds}, more than data.max_memory_gb = "
            f"{budget:.3g} GiB (cut the log, or raise data.max_memory_gb" + (", or lower data.folds" if folds else "")
            + ")", str(path))


def _read(path: Path, field_name: str, max_memory_gb: float | None = None, trainings: int = 1) -> dict:
    """The file's variables as float arrays (or scalars), by name; its size checked first (``check_log_size``)."""
    if not path.is_file():
        raise ConfigError(f"{field_name}: no such file {str(path)!r}")
    check_log_size(path, max_memory_gb, field_name, trainings)
    suffix = path.suffix.lower()
    try:
        if suffix == ".mat":
            from scipy.io import loadmat

            raw = {k: v for k, v in loadmat(str(path)).items() if not k.startswith("__")}
        elif suffix == ".npz":
            with np.load(path) as z:
                raw = {k: z[k] for k in z.files}
        else:
            with path.open(newline="") as fh:
                header = [h.strip() for h in next(csv.reader([fh.readline()]))]
                cols = np.loadtxt(fh, delimiter=",", dtype=np.float64, ndmin=2)
            cols = cols.reshape(-1, len(header)) if cols.size else np.zeros((0, len(header)))
            raw = {h: cols[:, i] for i, h in enumerate(header)}
    except ConfigError:
        raise
    except Exception as exc:  # noqa: BLE001 - any unreadable file is the same user error
        raise ConfigError(f"{field_name}: {str(path)!r} could not be read as {suffix} ({type(exc).__name__})") from None
    out = {}
    for k, v in raw.items():
        try:
            out[k] = np.asarray(v, dtype=np.float64).ravel()
        except (TypeError, ValueError):
            continue
    return out


def _variable(raw: dict, name: str, field_name: str, path: Path) -> np.ndarray:
    if name not in raw:
        raise ConfigError(f"{field_name}: {path.name} has no variable {name!r} (it has: {', '.join(sorted(raw))})")
    return raw[name]


def _finite_or_name(value) -> bool:
    """Whether ``value`` is a finite number, or not a number at all (a variable's name): never inf or NaN."""
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError):
        return True


def _scalar(raw: dict, value: str, field_name: str, path: Path) -> float:
    """A number, or the value of the file's scalar variable of that name."""
    try:
        x = float(value)
    except ValueError:
        x = _variable(raw, value, field_name, path)
        require(x.size == 1 and math.isfinite(float(x[0])), field_name, f"a finite scalar in {path.name}", value)
        return float(x[0])
    require(math.isfinite(x), field_name, "a finite number or the name of the file's variable", value)
    return x


def min_filter_samples(order: int = FILTER_ORDER) -> int:
    """Samples a forward-and-back Butterworth of ``order`` needs: more than its padding, 3 (order + 1)
    (``scipy.signal.filtfilt``'s default ``padlen``)."""
    return 3 * (order + 1) + 1


def zero_phase_velocity(q: np.ndarray, dt: float, cutoff_hz: float, order: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """(v, a): q low-passed by a Butterworth of ``order`` forward and back (zero phase), central differences."""
    from scipy.signal import butter, filtfilt

    b, a = butter(order, cutoff_hz, fs=1.0 / dt)
    qf = filtfilt(b, a, q)
    v = np.gradient(qf, dt)
    return v, np.gradient(v, dt)


def controller_velocity(q: np.ndarray, dt: float) -> np.ndarray:
    """What the EMPS controller saw: the backward difference of the 2-tap average, (q[k] - q[k-2]) / (2 dt)."""
    qa = 0.5 * (q + np.concatenate([q[:1], q[:-1]]))
    return np.diff(qa, prepend=qa[:1]) / dt


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with Path(path).open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def load_log(cfg: DataConfig) -> Log:
    """Read, check and convert the log of a file config; ConfigError naming the field and the file."""
    cfg.validate()
    require(cfg.is_file, "data.kind", "'file' to load a log", cfg.kind)
    path = cfg.resolved_path()
    raw = _read(path, "data.path", cfg.max_memory_gb, max(1, cfg.folds - 1))
    U = UNITS
    signals = {"time": _variable(raw, cfg.time, "data.time", path) * U["time"][cfg.time_unit]}
    if cfg.position:
        signals["position"] = _variable(raw, cfg.position, "data.position", path) * U["position"][cfg.position_unit]
    if cfg.velocity:
        signals["velocity"] = _variable(raw, cfg.velocity, "data.velocity", path) * U["velocity"][cfg.velocity_unit]
    gain = 1.0
    if cfg.force:
        signals["force"] = _variable(raw, cfg.force, "data.force", path) * U["force"][cfg.force_unit]
    if cfg.drive:
        gain = _scalar(raw, cfg.drive_gain, "data.drive_gain", path) * U["force"][cfg.force_unit]
        signals["drive"] = _variable(raw, cfg.drive, "data.drive", path)
    if cfg.reference:
        ref_unit = U["position"][cfg.position_unit] if cfg.reference_kind == "position" else U["velocity"][cfg.velocity_unit]
        signals["reference"] = _variable(raw, cfg.reference, "data.reference", path) * ref_unit
    if cfg.disturbance:
        signals["disturbance"] = _variable(raw, cfg.disturbance, "data.disturbance", path) * cfg.disturbance_scale
    n = signals["time"].shape[0]
    for key, x in signals.items():
        require(x.shape[0] == n, f"data.{key}", f"as long as data.time ({n} samples) in {path.name}", x.shape[0])
        bad = int(np.count_nonzero(~np.isfinite(x)))
        require(bad == 0, f"data.{key}", f"finite in {path.name} (NaN or inf samples)", f"{bad} non-finite")
    t = signals["time"]
    need = min_filter_samples()
    require(n >= need, "data.time", f"at least {need} samples in {path.name} (the zero-phase velocity's order-"
            f"{FILTER_ORDER} Butterworth, run forward and back, pads {need - 1} samples at each end)", n)
    steps = np.diff(t)
    require(bool(np.all(steps > 0)), "data.time", f"increasing in {path.name}", f"{int(np.sum(steps <= 0))} steps <= 0")
    dt = float(np.median(steps))
    dev = float(np.max(np.abs(steps - dt)) / dt)
    require(dev <= 0.01, "data.time", f"uniform within 1 % in {path.name}", f"steps deviate by {100 * dev:.3g} %")
    dt = float((t[-1] - t[0]) / (n - 1))
    t = t[0] + dt * np.arange(n)  # the uniform grid the recurrences assume
    if "position" in signals:
        q = signals["position"]
    else:  # integrate the recorded velocity (trapezoid) for a position
        vel = signals["velocity"]
        q = np.concatenate([[0.0], np.cumsum(0.5 * (vel[1:] + vel[:-1]) * dt)])
    moving = "data.position" if "position" in signals else "data.velocity"
    require(bool(np.ptp(q) > 0), moving, f"a log that moves: the position in {path.name} is constant "
            f"({q[0]:g} m over all {n} samples)", cfg.position or cfg.velocity)
    # the reference model (learning.reference) filters the position at this cut-off whatever the estimate
    require(cfg.velocity_cutoff_hz < 0.5 / dt, "data.velocity_cutoff_hz",
            f"< the Nyquist frequency {0.5 / dt:g} Hz of {path.name}", cfg.velocity_cutoff_hz)
    if cfg.velocity_estimate == "zero_phase":
        v, a = zero_phase_velocity(q, dt, cfg.velocity_cutoff_hz)
    elif cfg.velocity_estimate == "controller":
        v = controller_velocity(q, dt)
        a = np.gradient(v, dt)
    else:
        v = signals["velocity"]
        a = np.gradient(v, dt)
    disturbance = signals.get("disturbance", np.zeros(n))
    drive = signals.get("drive")
    if "force" in signals:
        force = signals["force"]
    else:
        force = gain * drive if cfg.disturbance_in_drive else gain * drive + disturbance
    require(bool(np.any(force != 0)), "data.force" if cfg.force else "data.drive",
            f"a force that is not zero throughout {path.name}", cfg.force or cfg.drive)
    gains = {}
    if cfg.controller.kind == "emps_cascade":
        require(drive is not None and "reference" in signals and "position" in signals, "data.controller.kind",
                "'none' for a log without drive, reference and position (emps_cascade re-runs them)",
                cfg.controller.kind)
        gains = {"kp": _scalar(raw, cfg.controller.kp, "data.controller.kp", path),
                 "kv": _scalar(raw, cfg.controller.kv, "data.controller.kv", path),
                 "saturation": cfg.controller.saturation}
    return Log(str(path), file_sha256(path), t, q, v, a, force, drive, gain, signals.get("reference"), disturbance,
               gains, cfg.controller.kind, cfg.reference_kind)


def controller_output(log: Log) -> np.ndarray:
    """The record's controller (``emps_cascade``) recomputed on the log's own positions, drive units:
    c[k] = clip(kv (kp (r[k] - q[k]) - (q[k] - q[k-2]) / (2 dt)), +-saturation) for k >= 2 (NaN before)."""
    require(log.controller == "emps_cascade" and log.drive is not None and log.reference is not None,
            "data.controller.kind", "emps_cascade on a log with data.drive and data.reference (the controller is "
            "recomputed)", log.controller)
    g, q = log.gains, log.q
    c = np.full(log.n, np.nan)
    dq = (q[2:] - q[:-2]) / (2 * log.dt)
    c[2:] = np.clip(g["kv"] * (g["kp"] * (log.reference[2:] - q[2:]) - dq), -g["saturation"], g["saturation"])
    return c


def drive_disturbance_share(log: Log) -> float:
    """How much of the known disturbance the recorded drive holds: the least-squares slope s of
    drive[k] - c[k] (``controller_output``) on disturbance[k] / drive_gain, over k >= 2 (dimensionless).

    s ~ 1: the drive already contains the disturbance (the benchmark's test record: its vir jumps by the
    pulse at every edge), so ``data.disturbance_in_drive=true``; s ~ 0: the drive is the controller's
    output alone and the disturbance acted beside it (``false``, the default). The controller's formula
    must fit the record (EMPS: 0.004 V rms) for s to mean anything.
    """
    require(bool(np.any(log.disturbance != 0)), "data.disturbance", "a disturbance that is not zero throughout "
            f"{Path(log.path).name}", None)
    x = log.disturbance[2:] / log.drive_gain
    r = log.drive[2:] - controller_output(log)[2:]
    return float(np.dot(r, x) / np.dot(x, x))


# ---------------------------------------------------------------------------------------------------
# split and windows
# ---------------------------------------------------------------------------------------------------
def split_index(log: Log, cfg: DataConfig) -> int:
    """First sample of the held-out span (the last heldout_fraction of the record)."""
    return int(round(log.n * (1.0 - cfg.heldout_fraction)))


def fold_bounds(k0: int, k1: int, folds: int) -> list[tuple[int, int]]:
    """The K contiguous blocks [a_i, b_i) of samples [k0, k1), as equal as integers allow, in time order."""
    edges = [k0 + int(round(i * (k1 - k0) / folds)) for i in range(folds + 1)]
    return [(edges[i], edges[i + 1]) for i in range(folds)]


def describe_span(log: Log, k0: int, k1: int) -> str:
    """Samples [k0, k1) of the log as 't0-t1 s (duration s, samples)'."""
    if k1 <= k0:
        return f"empty (0 samples at {log.t[min(k0, log.n - 1)]:.4g} s)"
    return f"{log.t[k0]:.4g}-{log.t[k1 - 1]:.4g} s ({(k1 - k0) * log.dt:.4g} s, {k1 - k0} samples)"


def window_length(log: Log, cfg: DataConfig, n_span: int, field_name: str = "data.segment_s", k0: int = 0) -> int:
    """Samples per window, round(segment_s / dt); ConfigError unless 2 <= L <= the span [k0, k0 + n_span)."""
    L = int(round(cfg.segment_s / log.dt))
    require(L >= 2 and L <= n_span, field_name,
            f"<= the span and >= 2 samples ({2 * log.dt:g} s): {Path(log.path).name} records "
            f"{describe_span(log, 0, log.n)}, the span is {describe_span(log, k0, k0 + n_span)}, asked for windows "
            f"of segment_s = {cfg.segment_s:g} s ({L} samples)", cfg.segment_s)
    return L


def reversal_indices(v: np.ndarray, v_min: float) -> np.ndarray:
    """Velocity sign changes: where v crosses zero between excursions beyond +-v_min (a hysteresis).

    Why a hysteresis: the zero-phase velocity dithers around zero at standstill; a crossing counts
    only once the velocity has been beyond v_min on each side. The index is the first sample of the
    new sign.
    """
    state, out, last_zero = 0, [], 0
    for k, x in enumerate(v):
        s = 1 if x > v_min else (-1 if x < -v_min else 0)
        if s and state and s != state:
            out.append(last_zero)
        if s:
            state = s
        if k and np.sign(v[k]) != np.sign(v[k - 1]):
            last_zero = k
    return np.asarray(out, dtype=int)


def start_indices(v: np.ndarray, dt: float, v_still: float, still_s: float) -> np.ndarray:
    """Starts from standstill: the first sample with |v| > v_still after >= still_s of |v| <= v_still."""
    still = np.abs(v) <= v_still
    need, run, out = int(round(still_s / dt)), 0, []
    for k, s in enumerate(still):
        if s:
            run += 1
        else:
            if run >= need and k > 0:
                out.append(k)
            run = 0
    return np.asarray(out, dtype=int)


@dataclass
class WindowRule:
    """How region=start and region=reverse windows are located in a log (and region=all cut)."""

    v_still: float = 1e-3  # m/s: standstill when |v| <= v_still ...
    still_s: float = 0.1  # ... for at least this long (s)
    v_reverse: float = 5e-3  # m/s, the reversal hysteresis (reversal_indices)
    before_s: float = 0.1  # s of the window before the event
    after_s: float = 0.4  # s after it


def window_starts(log: Log, region: str, lo: int, hi: int, L: int, rule: WindowRule, warmup: int = 0) -> np.ndarray:
    """First samples of the windows of ``region`` inside [lo, hi): all (contiguous), start or reverse.

    Each window's warm-up (``warmup`` samples before it) lies inside [0, hi) too.
    """
    span = describe_span(log, lo, hi)
    lo = max(lo, warmup)
    if region == "all":
        starts = np.arange(lo, hi - L + 1, L)
        require(starts.size > 0, "data.segment_s", f"short enough for one window after its warm-up in "
                f"{span} of {Path(log.path).name}: asked for {L * log.dt:g} s "
                f"(data.segment_s) after {warmup * log.dt:g} s (data.warmup_s)", L * log.dt)
        return starts
    v = log.v[lo:hi]
    if region == "start":
        events = start_indices(v, log.dt, rule.v_still, rule.still_s)
        what = (f"a start from standstill (|v| <= {rule.v_still * 1e3:g} mm/s for >= {rule.still_s * 1e3:g} ms, "
                "then moving)")
    else:
        events = reversal_indices(v, rule.v_reverse)
        what = f"a velocity sign change (beyond +-{rule.v_reverse * 1e3:g} mm/s on both sides)"
    before = int(round(rule.before_s / log.dt))
    starts = np.array([lo + e - before for e in events if e - before >= 0 and lo + e - before + L <= hi], dtype=int)
    require(starts.size > 0, "region.name", f"a region found in {Path(log.path).name}: no window of "
            f"{L * log.dt:g} s holds {what}", region)
    return starts


def event_times(log: Log, region: str, rule: WindowRule) -> np.ndarray:
    """Times (s) of the region's events over the whole log (for the figure)."""
    if region == "start":
        return log.t[start_indices(log.v, log.dt, rule.v_still, rule.still_s)]
    return log.t[reversal_indices(log.v, rule.v_reverse)]


def to_records(log: Log, starts: np.ndarray, L: int, offset: float, J: float = 0.0, B: float = 0.0,
               warmup: int = 0, labels: list[str] | None = None) -> Records:
    """Windows [s - warmup, s + L) as Records, the cost from ``warmup`` on (Records.start):
    u = force - offset (the nominal plant's input), v_meas = the learner's v, x_meas = the encoder
    position q (EMPS: qm; integrated from the velocity for a log without a position).

    ``friction`` carries the inverse-model friction u - J a - B v (for plots), ``v`` the learner's
    velocity too (a log has no true one).
    """
    require(bool(np.all(starts >= warmup)), "data.warmup_s", "shorter than the record before the first window",
            warmup * log.dt)
    idx = starts[:, None] + np.arange(-warmup, L)[None, :]
    f64 = lambda x: torch.as_tensor(np.ascontiguousarray(x), dtype=torch.float64)  # noqa: E731
    u = log.force[idx] - offset
    inverse = u - J * log.a[idx] - B * log.v[idx]
    labels = labels or [f"t={log.t[s]:.2f}s" for s in starts]
    return Records(f64(u), f64(log.v[idx]), f64(log.v[idx]), f64(inverse),
                   torch.full((len(starts),), warmup, dtype=torch.long), labels, x_meas=f64(log.q[idx]))
