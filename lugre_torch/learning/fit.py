"""Training a LuGre MBNN on a region's records (Fig. 5): ``fit``, the loop ``scripts/train.py`` runs.

``fit`` records the region's commands on the real plant, builds and
initializes the model (``build_model``), then runs epochs of the optimizer on
the cost of eq 25 until the first of:
- E < ``region.threshold`` (the paper's stop rule), not before ``region.min_epochs``;
- ``region.max_epochs``;
- a plateau: E fell less than ``min_rel_improvement`` over ``patience`` epochs;
- a non-finite cost (``stop_reason == "diverged"``; the last finite checkpoint is kept);
- with a validation score (``select``, on a log): ``select_patience`` epochs after its best
  (``stop_reason == "validation"``; the best epoch's weights are the result either way).
With ``out`` it writes ``checkpoint.pt`` there every ``checkpoint_every`` epochs
(atomically), and ``resume`` continues from it.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable, Optional

import torch
from tqdm import tqdm

from ..errors import ConfigError, require
from ..physics.commands import check_sampling
from ..physics.loop import Controller, Loop, PlantConfig
from ..physics.params import Stage
from ..physics.sensors import Sensors
from .checkpoint import CHECKPOINT, load_checkpoint, model_from_checkpoint, require_keys, save_checkpoint
from .closed_loop import LoopWindows, closed_loop_cost
from .data import DataConfig
from .identify import identify_lugre
from .mbnn import LuGreMBNN, MBNNConfig, input_features
from .objective import cost, residual_jacobian
from .optim import LevenbergMarquardt, OptimConfig, resolve_device
from .records import Records, RegionConfig, record


OBJECTIVE_FOR_LOGS = "paper"  # objective=default on a recorded log (docs/recorded-data.md: the measurement)


@dataclass
class TrainConfig:
    """One training run (the schema of ``scripts/train.py``); region and optim are the presets train.yaml picks
    (configs/region/start.yaml, configs/optim/lm.yaml), plant ``PlantConfig()`` (Table 1, as plant/table1.yaml)."""

    plant: PlantConfig = field(default_factory=PlantConfig)
    sensors: Sensors = field(default_factory=Sensors)
    controller: Controller = field(default_factory=Controller)
    model: MBNNConfig = field(default_factory=MBNNConfig)
    region: RegionConfig = field(default_factory=lambda: RegionConfig.preset("start"))
    data: DataConfig = field(default_factory=DataConfig)
    # paper: the nominal plant driven by the recorded force (Fig. 5, eq 25); closed_loop: a log's windows
    # re-run through its controller (learning.closed_loop); default: paper on simulated records, the
    # measured better one (OBJECTIVE_FOR_LOGS) on a log
    objective: str = "default"
    optim: OptimConfig = field(default_factory=lambda: OptimConfig.preset("lm"))
    seed: int = 0  # network initialization
    device: str = "cpu"  # cpu | cuda | auto
    method: str = "scan"  # scan (fast path) | loop | step (reference)
    resume: bool = False  # continue from checkpoint.pt in the run directory
    overwrite: bool = False  # allow a new run into a directory that holds a finished run's outputs
    checkpoint_every: int = 1  # epochs
    patience: int = 20  # stop when E improved < min_rel_improvement over this many epochs (0: never)
    min_rel_improvement: float = 0.01
    # with a validation score (fit's select: a log's closed-loop validation cost): stop this many epochs after
    # its best (the best epoch is the result either way; 0: never)
    select_patience: int = 10
    tensorboard: bool = True
    threads: Optional[int] = None  # torch intra-op threads; null: SLURM_CPUS_PER_TASK if set, else torch's default

    @property
    def resolved_objective(self) -> str:
        """The objective that runs: ``objective``, or for 'default' the paper's on simulated records and
        OBJECTIVE_FOR_LOGS on a recorded log."""
        if self.objective != "default":
            return self.objective
        return OBJECTIVE_FOR_LOGS if self.data.is_file else "paper"

    def validate(self, region_path: str = "region") -> "TrainConfig":
        """region_path: the key of ``region`` in the errors (reproduce.py's start_region, reverse_region)."""
        self.region.validate(region_path)
        self.data.validate()
        require(self.objective in ("default", "paper", "closed_loop"), "objective",
                "one of 'default', 'paper', 'closed_loop'", self.objective)
        for key in ("start_positions", "dwell_s"):
            require(not self.data.is_file or list(getattr(self.region, key)) == [0.0], f"{region_path}.{key}",
                    "[0.0] with a recorded log (its windows start where the log was)", list(getattr(self.region, key)))
        require(self.data.is_file or self.region.name != "all", f"{region_path}.name",
                "'start' or 'reverse' with data=simulated ('all' trains on a recorded log's whole span)",
                self.region.name)
        require(self.resolved_objective == "paper" or self.data.is_file, "objective",
                "'paper' or 'default' with data=simulated (closed_loop re-runs a recorded log's controller)",
                self.objective)
        require(self.resolved_objective == "paper" or self.optim.name != "lm", "optim",
                "adam or sgd with objective=closed_loop (Levenberg-Marquardt needs eq 25's residuals)",
                self.optim.name)
        self.model.validate()
        self.optim.validate()
        resolve_device(self.device)
        require(self.method in ("scan", "loop", "step"), "method", "one of 'scan', 'loop', 'step'", self.method)
        self.region.check_sensor_model(self.sensors.estimator, region_path)
        require(self.seed >= 0, "seed", "an integer >= 0", self.seed)
        require(self.checkpoint_every >= 1, "checkpoint_every", ">= 1", self.checkpoint_every)
        require(self.threads is None or self.threads >= 1, "threads", "an integer >= 1, or null", self.threads)
        require(self.patience >= 0, "patience", ">= 0", self.patience)
        require(self.select_patience >= 0, "select_patience", ">= 0", self.select_patience)
        require(0 <= self.min_rel_improvement < 1, "min_rel_improvement", "in [0, 1)", self.min_rel_improvement)
        r = self.region
        # training holds the records as tensors and the nets' features, activations and gradients: ~1 kB a sample
        self.plant.check_memory((r.n_train + r.n_heldout) * r.duration, 1024, f"{region_path}.duration")
        loop = self.plant.loop(self.sensors, self.controller)
        if self.region.name == "reverse":
            check_sampling(self.region.frequency_hz[1], loop.dt, f"{region_path}.frequency_hz")
        return self


def build_model(cfg: TrainConfig, records: Records | None = None) -> tuple[LuGreMBNN, dict]:
    """The MBNN of cfg.model for the region, initialized as cfg.model.init says; and a report.

    'identified' needs the training records: the analytic functions' LuGre
    parameters are re-identified on them (``identify_lugre``). A residual
    model (``model.residual``) keeps those functions as its prior, its nets
    start at zero correction; a plain one fits its nets to them.
    """
    nominal = cfg.model.prior_friction(cfg.plant.nominal.friction)
    torch.manual_seed(cfg.seed)
    model = LuGreMBNN(cfg.model, nominal, cfg.plant.dt, cfg.region.stribeck)
    report: dict = {}
    if cfg.model.init == "random":
        model.reset_random(cfg.seed)
        return model, report
    target = nominal
    if cfg.model.init == "identified":
        if records is None:
            raise ValueError("build_model: init 'identified' needs the training records")
        ripple_cols = cfg.model.ripple_features if cfg.model.identify_ripple else []
        ripple = None
        if ripple_cols:  # the ripple features depend on the measured position alone
            ripple = input_features(cfg.model, records.v_meas, records.x_meas)[..., ripple_cols]
        identified, report = identify_lugre(replace(cfg.plant.nominal, friction=nominal), records, cfg.plant.dt,
                                            cfg.region.stribeck,
                                            input_lead=cfg.model.input_lead, identify_plant=cfg.model.identify_plant,
                                            ripple=ripple, identify_sigma0=cfg.model.identify_sigma0)
        target = identified.friction
    if cfg.model.residual:  # the analytic functions stay as the prior; the nets start at zero correction
        model.use_prior(target)
        if "identified_ripple" in report:  # a_nn starts as the identified ripple
            with torch.no_grad():
                model.a_nn.linear.weight[0, ripple_cols] = torch.tensor(report["identified_ripple"],
                                                                        dtype=model.a_nn.linear.weight.dtype)
    else:
        with torch.no_grad():
            model.sigma1_gain.fill_(target.sigma1 / nominal.sigma1)
        model.fit_analytic(target, seed=cfg.seed)
    return model, report


def training_plant(cfg: TrainConfig, init_report: dict) -> Stage:
    """The nominal plant the cost runs through: the config's, with J and B re-identified if init did so."""
    return replace(cfg.plant.nominal, **init_report.get("identified_plant", {}))


# what defines the records and the model: a resumed run must agree on all of it. The stop rules
# (region.threshold, max_epochs, min_epochs, patience), the device and the method may change.
RESUME_KEYS = ("plant", "sensors", "controller", "model", "region", "data", "optim.name", "seed")
RESUME_FREE = ("region.threshold", "region.max_epochs", "region.min_epochs")


class Unset:
    """A key the checkpoint's saved config lacks (saved before the key existed); ``default`` is its schema default."""

    def __init__(self, default) -> None:
        self.default = default

    def __repr__(self) -> str:
        return f"unset (saved before the key existed; its default is {self.default!r})"


_NO_DEFAULT = object()


def resume_difference(old: dict, new: dict, defaults: Optional[dict] = None) -> tuple[str, object, object] | None:
    """The first (dotted key, old value, new value) of ``RESUME_KEYS`` in which two resolved configs differ.

    A key the old config lacks (a checkpoint from before the key existed) is the same as long as the new value
    is its schema default (``defaults``, the resolved config of ``TrainConfig()`` unless given): the old run
    ran without the setting, which is what the default means; another value is a difference, reported with an
    ``Unset`` as the old value. A key with no schema default (in a free-form dict) is skipped. Tuples and lists
    are the same value (a config gives lists).
    """
    import json

    def norm(x):
        return json.loads(json.dumps(x, default=str))

    def walk(a, b, d, path):
        if path in RESUME_FREE:
            return None
        if isinstance(a, dict) and isinstance(b, dict):
            for k in b:
                dk = d.get(k, _NO_DEFAULT) if isinstance(d, dict) else _NO_DEFAULT
                found = walk(a[k], b[k], dk, f"{path}.{k}") if k in a else missing(b[k], dk, f"{path}.{k}")
                if found:
                    return found
            return None
        return (path, a, b) if a != b else None

    def missing(b, d, path):  # the new value b of a key the old config lacks, against its default d
        if path in RESUME_FREE or d is _NO_DEFAULT:
            return None
        if isinstance(b, dict) and isinstance(d, dict):  # a whole new section: key by key
            for k in b:
                found = missing(b[k], d.get(k, _NO_DEFAULT), f"{path}.{k}")
                if found:
                    return found
            return None
        return (path, Unset(d), b) if b != d else None

    old, new = norm(old), norm(new)
    defaults = norm(asdict(TrainConfig()) if defaults is None else defaults)
    for key in RESUME_KEYS:
        head, _, rest = key.partition(".")
        a, b, d = old.get(head), new.get(head), defaults.get(head, _NO_DEFAULT)
        present = head in old
        if rest:
            present = isinstance(a, dict) and rest in a
            a = a.get(rest) if isinstance(a, dict) else None
            b = b.get(rest) if isinstance(b, dict) else None
            d = d.get(rest, _NO_DEFAULT) if isinstance(d, dict) else _NO_DEFAULT
        if b is None:
            continue
        found = missing(b, d, key) if not present else (walk(a, b, d, key) if a is not None else None)
        if found:
            return found
    return None


def make_optimizer(cfg: OptimConfig, model: LuGreMBNN):
    """The optimizer of ``optim.name`` over the model's parameters."""
    if cfg.name == "lm":
        return LevenbergMarquardt(model.parameters(), cfg.lm_lambda)
    if cfg.name == "adam":
        return torch.optim.Adam(model.parameters(), lr=cfg.lr)
    return torch.optim.SGD(model.parameters(), lr=cfg.lr)


def check_optimizer_state(cfg: OptimConfig, model: LuGreMBNN, state: dict, field_name: str) -> None:
    """ConfigError ``<field_name>: optimizer...`` unless a checkpoint's optimizer state loads into the optimizer of
    ``cfg`` over ``model``'s parameters (a probe: nothing is trained)."""
    try:
        make_optimizer(cfg, model).load_state_dict(state)
    except ConfigError as exc:
        raise ConfigError(f"{field_name}: {exc}") from None
    except (KeyError, IndexError, TypeError, ValueError, RuntimeError) as exc:
        why = str(exc).splitlines()[0] if str(exc) else ""
        raise ConfigError(f"{field_name}: optimizer: the state does not fit optim.name={cfg.name!r} "
                          f"({type(exc).__name__}{': ' + why if why else ''})") from None


@dataclass
class FitResult:
    """What ``fit`` produced. Costs in (mm/s)^2 (eq 25 over the window)."""

    model: LuGreMBNN
    nominal: Stage  # the nominal plant the cost ran through (J, B re-identified with model.identify_plant)
    history: dict  # per epoch: cost, heldout_cost, lr (or LM damping), grad_norm; initial_cost, init_report
    stop_reason: str  # threshold | max_epochs | plateau | validation | diverged
    train: Records
    heldout: Records
    threshold: float
    earlier_s: float = 0.0  # wall time (s) of the runs this one resumed

    @property
    def epochs(self) -> int:
        return len(self.history["cost"])

    @property
    def converged(self) -> bool:
        return bool(self.history["cost"]) and self.history["cost"][-1] < self.threshold

    @property
    def init_report(self) -> dict:
        return self.history.get("init_report", {})


def fit(cfg: TrainConfig, *args, **kwargs) -> FitResult:
    """Train the MBNN of ``cfg`` on its region's records to the end; see the module docstring for the stop rules
    and ``fit_epochs`` for the arguments (the same, in the same order)."""
    return finish(fit_epochs(cfg, *args, **kwargs))


def finish(run, stop: Optional[str] = None) -> FitResult:
    """Drive a ``fit_epochs`` generator to its end, or with ``stop`` (a stop_reason) end it after the epoch it
    last yielded; returns its FitResult."""
    try:
        if stop is not None:
            run.send(stop)
        while True:
            next(run)
    except StopIteration as done:
        return done.value


def fit_epochs(cfg: TrainConfig, out: Optional[Path] = None, cfg_dict: Optional[dict] = None,
               on_epoch: Optional[Callable[[int, dict], None]] = None, progress: bool = True,
               records: Optional[tuple[Records, Records]] = None,
               closed_loop: Optional[tuple[Callable, LoopWindows, LoopWindows]] = None,
               checkpoint_extra: Optional[dict] = None,
               select: Optional[Callable[[LuGreMBNN, Stage], float]] = None,
               snapshot: Optional[Callable[[int, LuGreMBNN], None]] = None,
               initial: Optional["FitResult"] = None, correction_span: float = 0.0, rest_speed: float = 0.0):
    """``fit`` one epoch at a time: a generator that yields the number of epochs done after each epoch whose
    own stop rules let training go on, and returns the FitResult (``finish`` drives it). Sending it a
    stop_reason ends it after that epoch, as its own rules would (the best-scoring epoch's weights, the final
    checkpoint): what trains several runs in lockstep (the folds of a log, stopped on their mean score).

    out: directory for ``checkpoint.pt`` (None: no checkpoint; ``cfg.resume`` needs one).
    cfg_dict: the resolved config stored in the checkpoint (default ``asdict(cfg)``).
    on_epoch: called after each epoch with (epoch, {cost, heldout_cost, lr, grad_norm}) (e.g. TensorBoard).
    records: (train, heldout) to learn from instead of recording the region's commands on cfg's plant.
    closed_loop: for objective closed_loop, (plant_of, training windows, the second set's windows: a log's
    validation windows); plant_of(nominal Stage) is the record's ``RecordPlant`` for the identified nominal plant.
    checkpoint_extra: stored in the checkpoint under "log" (a log's offset, file and sha256).
    select: a validation score (lower is better) of (model, nominal plant) before the first epoch and after each;
    the best epoch's weights are the result and the final checkpoint (history "selected_epoch", "select").
    snapshot: called with (epoch, model) after the init (epoch 0) and each epoch, before any selection.
    initial: start from this result's trained model and nominal plant instead of ``build_model``'s init.
    correction_span: for a new model, its ``LuGreMBNN.set_correction_span`` (m/s; a log's: data.correction_span
    times the training span's peak speed; a residual model's only); 0: none. A resumed or initial model keeps its own.
    rest_speed: likewise its ``LuGreMBNN.set_rest_speed`` (m/s; a log's: data.rest_counts encoder counts per
    sample); 0: none.
    """
    cfg.validate()
    t0 = time.time()
    device = resolve_device(cfg.device)
    loop: Loop = cfg.plant.loop(cfg.sensors, cfg.controller)
    cfg_dict = asdict(cfg) if cfg_dict is None else cfg_dict
    ck_path = Path(out) / CHECKPOINT if out is not None else None

    ck = _resumed_checkpoint(cfg, ck_path, out) if cfg.resume else None  # checked before any work is done
    say = print if progress else (lambda *a, **k: None)
    train, heldout = records if records is not None else _region_records(cfg, loop, say)
    model, init_report = _starting_model(cfg, train, ck, initial, say)
    if ck is None and initial is None and cfg.model.residual:  # a plain MBNN has no prior
        if correction_span:
            model.set_correction_span(correction_span)
        if rest_speed:
            model.set_rest_speed(rest_speed)
    nominal = training_plant(cfg, init_report)
    opt = make_optimizer(cfg.optim, model)
    history, epoch0 = {"cost": [], "heldout_cost": [], "lr": [], "grad_norm": []}, 0
    if ck is not None:  # the interrupted run's weights, optimizer state and history
        model.load_state_dict(ck["state_dict"])
        opt.load_state_dict(ck["optimizer"])
        history, epoch0 = ck["history"], ck["epoch"]
        say(f"resuming from epoch {epoch0}")
    earlier_s = history.get("elapsed_s", 0.0)  # the wall time of the runs this one resumes

    train, heldout = train.to(device), heldout.to(device)
    model.to(device)

    def save(epoch: int) -> None:
        history["elapsed_s"] = earlier_s + time.time() - t0
        if ck_path is not None:
            save_checkpoint(ck_path, model, opt, cfg_dict, cfg, nominal, epoch, history, checkpoint_extra)

    objective = _objective(cfg, model, nominal, train, closed_loop, device)

    def evaluate(rec):
        with torch.no_grad():
            return float(objective(rec))

    best: dict = {}
    consider = lambda epoch: _consider(epoch, model, nominal, snapshot, select, history, best)  # noqa: E731
    if epoch0 == 0:
        consider(0)
        history["initial_cost"] = evaluate(train)
        history["init_report"] = init_report
        save(0)  # a finite checkpoint exists from the start
    # a resumed run that had already met the threshold (past min_epochs) trains no further
    done = len(history["cost"]) >= max(1, cfg.region.min_epochs) and history["cost"][-1] < cfg.region.threshold
    stop_reason = "threshold" if done else "max_epochs"
    bar = tqdm(range(epoch0, cfg.region.max_epochs), initial=epoch0, total=cfg.region.max_epochs,
               desc=f"train {cfg.region.name}", unit="epoch", disable=not progress)
    for epoch in bar:
        if done:
            break
        e, rate, grad_norm = _step(cfg, opt, model, nominal, train, objective, evaluate)
        if not math.isfinite(e):
            stop_reason = "diverged"
            history.update(diverged_epoch=epoch + 1, diverged_cost=e)
            break
        if grad_norm is None:  # LM: the gradient's norm at the accepted weights, for the history
            grad_norm = _grad_norm(model, nominal, train, cfg.method)
        e_ho = evaluate(heldout)
        values = {"cost": e, "heldout_cost": e_ho, "lr": rate, "grad_norm": grad_norm}
        for key, val in values.items():
            history[key].append(val)
        consider(epoch + 1)
        if on_epoch is not None:
            on_epoch(epoch + 1, values)
        bar.set_postfix(E=f"{e:.4g}", heldout=f"{e_ho:.4g}", refresh=False)
        if (epoch + 1) % cfg.checkpoint_every == 0:
            save(epoch + 1)
        reason = _stop_rule(cfg, epoch + 1, e, history["cost"], best.get("epoch"))
        if not reason and epoch + 1 < cfg.region.max_epochs:
            reason = yield epoch + 1
        if reason:
            stop_reason = reason
            break
    bar.close()
    if "state" in best:  # the selected epoch's weights are the result
        model.load_state_dict(best["state"])
        history["selected_epoch"] = best["epoch"]
    if stop_reason != "diverged":  # a diverged run keeps its last finite checkpoint
        save(len(history["cost"]))
    return FitResult(model, nominal, history, stop_reason, train, heldout, cfg.region.threshold, earlier_s)


def _resumed_checkpoint(cfg: TrainConfig, ck_path: Optional[Path], out) -> dict:
    """The checkpoint ``resume=true`` continues, refused (ConfigError) when missing or of another experiment."""
    if ck_path is None or not ck_path.exists():
        raise ConfigError(f"resume: no {CHECKPOINT} in the run directory {str(out)!r}; "
                          "pass hydra.run.dir=<the interrupted run's directory>")
    ck = load_checkpoint(ck_path, "resume")
    changed = resume_difference(ck.get("config", {}), asdict(cfg))
    if ck["region"] != cfg.region.name:
        changed = ("region.name", ck["region"], cfg.region.name)
    if changed:
        key, old, new = changed
        raise ConfigError(f"resume: {key} is {new!r} here but {old!r} in the checkpoint's run; resume continues "
                          "the same experiment (start a new run directory for another)")
    require_keys(ck, ("epoch", "optimizer", "history.cost", "history.heldout_cost", "history.lr",
                      "history.grad_norm"), "resume")
    check_optimizer_state(cfg.optim, model_from_checkpoint(ck, "resume"), ck["optimizer"], "resume")
    return ck


def _region_records(cfg: TrainConfig, loop: Loop, say) -> tuple[Records, Records]:
    """The region's training and held-out commands run on the real plant (``records.record``)."""
    say(f"recording {cfg.region.n_train} + {cfg.region.n_heldout} '{cfg.region.name}' commands on the "
        f"'{cfg.plant.simulated}' plant ...")
    return record(loop, cfg.region), record(loop, cfg.region, heldout=True)


def _grad_norm(model: LuGreMBNN, nominal: Stage, train: Records, method: str) -> float:
    """|dE/dw| of the nominal-plant cost over every weight."""
    grads = torch.autograd.grad(cost(model, nominal, train, method), list(model.parameters()))
    return float(torch.sqrt(sum((g * g).sum() for g in grads)))


def _consider(epoch: int, model: LuGreMBNN, nominal: Stage, snapshot, select, history: dict, best: dict) -> None:
    """After the init (epoch 0) and each epoch: ``snapshot`` the model, and with ``select`` record its validation
    score (history["select"]) and keep the best-scoring epoch's weights in ``best``."""
    if snapshot is not None:
        snapshot(epoch, model)
    if select is None:
        return
    with torch.no_grad():
        score = float(select(model, nominal))
    history.setdefault("select", []).append(score)
    if math.isfinite(score) and score < best.get("score", math.inf):
        best.update(score=score, epoch=epoch, state={k: v.clone() for k, v in model.state_dict().items()})


def _starting_model(cfg: TrainConfig, train: Records, ck: Optional[dict], initial: Optional["FitResult"],
                    say) -> tuple[LuGreMBNN, dict]:
    """(model, init report) training starts from: a resumed checkpoint's (its weights are loaded later, so the
    slower initial fit is skipped), a trained result's (its weights and nominal plant), or ``build_model``'s."""
    if ck is not None:
        model = LuGreMBNN(cfg.model, cfg.plant.nominal.friction, cfg.plant.dt, cfg.region.stribeck)
        return model, ck["history"].get("init_report", {})
    if initial is not None:
        model = LuGreMBNN(cfg.model, cfg.plant.nominal.friction, cfg.plant.dt, cfg.region.stribeck)
        model.load_state_dict(initial.model.state_dict())
        return model, initial.init_report
    model, init_report = build_model(cfg, train)
    if init_report:
        found = {**init_report["identified"], **init_report.get("identified_plant", {})}
        say("identified parameters: " + ", ".join(f"{k} = {v:.4g}" for k, v in found.items())
            + (f", ripple {[round(a, 4) for a in init_report['identified_ripple']]} x Fc"
               if "identified_ripple" in init_report else ""))
    return model, init_report


def _objective(cfg: TrainConfig, model: LuGreMBNN, nominal: Stage, train: Records, closed_loop, device):
    """records -> E in (mm/s)^2 with autograd: the nominal-plant cost (Fig. 5, eq 25), or a log's closed loop
    re-run over the training windows (for ``train``) or the second set's (for any other records)."""
    if cfg.resolved_objective != "closed_loop":
        return lambda rec: cost(model, nominal, rec, cfg.method)
    if closed_loop is None:
        raise ValueError("fit: objective closed_loop needs the log's windows (closed_loop=...)")
    plant_of, w_train, w_held = closed_loop
    rplant = plant_of(nominal)
    w_train, w_held = w_train.to(device), w_held.to(device)
    return lambda rec: closed_loop_cost(model, rplant, w_train if rec is train else w_held)


def _step(cfg: TrainConfig, opt, model: LuGreMBNN, nominal: Stage, train: Records, objective, evaluate):
    """One epoch's update: (E after it, the rate: LM's damping or the learning rate, the gradient norm: None for
    LM, whose norm is taken at the accepted weights once E is known finite)."""
    if cfg.optim.name == "lm":
        _, e = opt.step(lambda: residual_jacobian(model, nominal, train), lambda: evaluate(train))
        return e, opt.lam, None
    opt.zero_grad()
    objective(train).backward()
    grad_norm = float(torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.optim.grad_clip or float("inf")))
    opt.step()
    return evaluate(train), cfg.optim.lr, grad_norm


def _stop_rule(cfg: TrainConfig, epochs: int, e: float, costs: list[float], best_epoch: Optional[int]) -> str:
    """Why training stops after ``epochs`` epochs at cost E ('' to go on): not before region.min_epochs; then
    E < region.threshold (the paper's rule), no better validation score for select_patience epochs, or a plateau
    (E fell less than min_rel_improvement over patience epochs)."""
    if epochs < cfg.region.min_epochs:
        return ""
    if e < cfg.region.threshold:
        return "threshold"
    if cfg.select_patience and best_epoch is not None and epochs - best_epoch >= cfg.select_patience:
        return "validation"
    p = cfg.patience
    if p and len(costs) > p and e > (1 - cfg.min_rel_improvement) * costs[-1 - p]:
        return "plateau"
    return ""
