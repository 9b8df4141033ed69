"""``scripts/reproduce.py``: the whole paper in one command.

Records each region's training commands, trains the motion-start and the
reversal network, chooses the settings on the closed-loop validation set
(``selection``: the input lead, both networks' epochs, the time blend, the
rounds of learning from compensated records; Tables 2-5 are never looked at),
then runs the compensation comparison (Tables 2-5) with the chosen settings
only: results.json, results.md, fig11-14.png, summary.json, the chosen
networks as selected_start.pt / selected_reverse.pt, and the training runs
(train_start/, train_reverse/: the chosen lead's; lead_<L>/train_*/: the other
lead candidates' screening runs; round_<r>/train_*/: the rounds).
"""
from __future__ import annotations

import copy
import dataclasses
import json
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Optional

from ..errors import require
from ..files import write_text
from ..learning.checkpoint import save_checkpoint
from ..learning.fit import FitResult, TrainConfig
from ..learning.mbnn import LuGreMBNN, MBNNConfig, pair_arrays
from ..learning.optim import OptimConfig
from ..learning.records import Records, RegionConfig, concat_records, record
from ..physics.loop import Controller, PlantConfig
from ..physics.sensors import Sensors
from .baselines import BlendConfig, identified_prior, mbnn_compensator
from ..report.tables import cell_reduction
from .compensate import (CaseConfig, CompensateConfig, Networks, PhaseConfig, RobustnessConfig, _default_cases,
                         evaluate, lineup, write_outputs)
from .selection import RoundsConfig, SelectionConfig, Validator, choose, rule_text
from .train import run as train_run

REGIONS = ("start", "reverse")
# the settings chosen by hand (looking at Tables 2-5) before the validation set existed
HAND_PICKED = {"input_lead": 0.5, "identify_plant": True, "start_epochs": "30 (min_epochs, at most 60)",
               "reverse_epochs": "until the threshold 0.02 (mm/s)^2, at most 60", "blend_default": "time", "blend_t1": 0.4,
               "blend_t2": 0.6,
               "rounds": "0 (none)"}


@dataclass
class StartConditions:
    """A candidate for the start records of the 'mbnn_inputs' variant: region.start_positions (m) and
    region.dwell_s (s) of ``start_region`` (``RegionConfig``)."""

    start_positions: list[float] = field(default_factory=lambda: [0.0])
    dwell_s: list[float] = field(default_factory=lambda: [0.0])

    @classmethod
    def of(cls, region: RegionConfig) -> "StartConditions":
        """The region's own."""
        return cls(list(region.start_positions), list(region.dwell_s))

    def as_dict(self) -> dict[str, list[float]]:
        return {"start_positions": [float(x) for x in self.start_positions], "dwell_s": [float(d) for d in self.dwell_s]}


@dataclass
class ReproduceConfig:
    """The schema of ``scripts/reproduce.py``. The two trainings it runs are train.py's (``train_config``): the
    same group options (plant, sensors, controller, model, optim), the regions' presets (``start_region`` is
    ``RegionConfig.preset("start")``, as region=start; configs/reproduce.yaml composes them from the same files
    and states what it changes: their epoch budgets) and TrainConfig's own settings (seed, patience, ...: their
    defaults are TrainConfig's, not copies)."""

    plant: PlantConfig = field(default_factory=PlantConfig)
    sensors: Sensors = field(default_factory=Sensors)
    controller: Controller = field(default_factory=Controller)
    model: MBNNConfig = field(default_factory=MBNNConfig)
    optim: OptimConfig = field(default_factory=lambda: OptimConfig.preset("lm"))
    # the motion-start and the reversal network's training commands (their budgets in this run: configs/reproduce.yaml)
    start_region: RegionConfig = field(default_factory=lambda: RegionConfig.preset("start"))
    reverse_region: RegionConfig = field(default_factory=lambda: RegionConfig.preset("reverse"))
    max_epochs: Optional[int] = None  # caps both regions' epochs and the epoch candidates (null: no cap)
    seed: int = TrainConfig.seed
    device: str = TrainConfig.device
    patience: int = TrainConfig.patience
    min_rel_improvement: float = TrainConfig.min_rel_improvement
    tensorboard: bool = TrainConfig.tensorboard
    threads: Optional[int] = TrainConfig.threads  # torch intra-op threads of the training; null: torch's default
    blend: BlendConfig = field(default_factory=BlendConfig)
    cases: dict[str, CaseConfig] = field(default_factory=_default_cases)  # the test: Tables 2-5
    robustness: RobustnessConfig = field(default_factory=RobustnessConfig)
    phase: PhaseConfig = field(default_factory=PhaseConfig)
    selection: SelectionConfig = field(default_factory=SelectionConfig)  # the validation set and what it chooses
    training: RoundsConfig = field(default_factory=RoundsConfig)  # rounds of learning from compensated records
    # model.inputs of an 'mbnn_inputs' variant (the MBNN with more inputs than the velocity): when non-empty, a
    # second pair of networks trains with these inputs (the chosen lead; its epochs, blend and rounds chosen on the
    # validation set like the velocity-only pair's), the tables get its column, and 'mbnn' is whichever of the two
    # pairs scores lower on the validation set. null: the plant's entry in ``inputs_for_plant``; []: no variant
    mbnn_inputs: Optional[list[str]] = None
    # the variant's inputs for each plant name (mbnn_inputs=null); a plant not named has none (configs/reproduce.yaml)
    inputs_for_plant: dict[str, list[str]] = field(default_factory=dict)
    # the start conditions the 'mbnn_inputs' variant's start network is screened on besides start_region's own
    # (region.start_positions, region.dwell_s; each a mapping with those two keys), chosen on the validation set
    # (``_start_conditions``). null: the plant's entry in ``start_conditions_for_plant``; []: none
    start_conditions: Optional[list[StartConditions]] = None
    start_conditions_for_plant: dict[str, list[StartConditions]] = field(default_factory=dict)
    plots: bool = True
    overwrite: bool = False  # allow a new run into a directory that holds a finished run's outputs

    def train_config(self, region: RegionConfig) -> TrainConfig:
        if self.max_epochs is not None:
            region = dataclasses.replace(region, max_epochs=self.max_epochs,
                                         min_epochs=min(region.min_epochs, self.max_epochs))
        return TrainConfig(plant=self.plant, sensors=self.sensors, controller=self.controller, model=self.model,
                           region=region, optim=self.optim, seed=self.seed, device=self.device,
                           patience=self.patience, min_rel_improvement=self.min_rel_improvement,
                           tensorboard=self.tensorboard, threads=self.threads)

    def validate(self) -> "ReproduceConfig":
        require(self.start_region.name == "start", "start_region.name", "'start'", self.start_region.name)
        require(self.reverse_region.name == "reverse", "reverse_region.name", "'reverse'", self.reverse_region.name)
        require(self.max_epochs is None or self.max_epochs >= 1, "max_epochs", ">= 1 or null", self.max_epochs)
        self.start_region.validate("start_region")  # first, so an error names the reproduce key
        self.reverse_region.validate("reverse_region")
        self.start_region.check_sensor_model(self.sensors.estimator, "start_region")
        self.reverse_region.check_sensor_model(self.sensors.estimator, "reverse_region")
        self.training.validate()
        if self.selection.enabled:
            self.selection.validate(self.plant)
        self.train_config(self.start_region).validate("start_region")
        self.train_config(self.reverse_region).validate("reverse_region")
        if self.inputs_variant():
            dataclasses.replace(self.model, inputs=self.inputs_variant()).validate("mbnn_inputs")
        path = "start_conditions" if self.start_conditions is not None else f"start_conditions_for_plant.{self.plant.name}"
        for i, cond in enumerate(self.start_condition_candidates()):
            dataclasses.replace(self.start_region, **cond).validate(f"{path}.{i}")
        self.compensate_config("x", "y").validate()
        return self

    def inputs_variant(self) -> list[str]:
        """The variant's model.inputs: ``mbnn_inputs``, or the plant's in ``inputs_for_plant`` when it is null
        ([]: none; a plant not named there has none)."""
        if self.mbnn_inputs is None:
            return list(self.inputs_for_plant.get(self.plant.name, []))
        return list(self.mbnn_inputs)

    def start_condition_candidates(self) -> list[dict[str, list[float]]]:
        """``start_conditions``, or the plant's in ``start_conditions_for_plant`` when it is null."""
        conds = self.start_conditions if self.start_conditions is not None else \
            self.start_conditions_for_plant.get(self.plant.name, [])
        return [c.as_dict() if isinstance(c, StartConditions) else StartConditions(**c).as_dict() for c in conds]

    def compensate_config(self, start_ck: str, reverse_ck: str, blend: BlendConfig | None = None) -> CompensateConfig:
        return CompensateConfig(plant=self.plant, sensors=self.sensors, controller=self.controller,
                                start_checkpoint=start_ck, reverse_checkpoint=reverse_ck, blend=blend or self.blend,
                                cases=self.cases, robustness=self.robustness, phase=self.phase, plots=self.plots)


# ----------------------------------------------------------------------------------------------
# training with snapshots
# ----------------------------------------------------------------------------------------------
def _cpu_state(model: LuGreMBNN) -> dict:
    """A copy of ``model``'s weights on the CPU (a snapshot that later training steps leave as it is)."""
    return {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}


@dataclass
class Trained:
    """One network's training run: its result, its run directory and its weights at the wanted epochs."""

    result: FitResult
    cfg: TrainConfig
    out: Path
    states: dict[int, dict] = field(default_factory=dict)

    def model(self, epoch: int) -> LuGreMBNN:
        """The network as it was after ``epoch`` epochs (0: the init)."""
        model = copy.deepcopy(self.result.model).cpu()
        model.load_state_dict(self.states[epoch])
        return model

    def metrics(self, epoch: int) -> dict[str, Any]:
        """metrics.json of the run, with cost, held-out cost and epochs at ``epoch`` (the trained epochs beside)."""
        m = json.loads((self.out / "metrics.json").read_text())
        h = self.result.history
        m.update(trained_epochs=m["epochs"], epochs=epoch, selected_epoch=epoch,
                 cost=h["cost"][epoch - 1] if epoch else h.get("initial_cost"),
                 heldout_cost=h["heldout_cost"][epoch - 1] if epoch else None,
                 converged=bool(epoch) and h["cost"][epoch - 1] < m["threshold"])
        return m


def _capped(epochs: list[int], cap: Optional[int]) -> list[int]:
    values = sorted({int(e) for e in epochs})
    return sorted({min(e, cap) for e in values}) if cap is not None else values


def train_network(cfg: TrainConfig, out: Path, records: tuple[Records, Records], keep: set[int],
                  previous: Optional[Trained] = None, initial: Optional[FitResult] = None) -> Trained:
    """Train (or, with ``previous``, go on training) one network, keeping its weights at the epochs ``keep``."""
    out.mkdir(parents=True, exist_ok=True)
    states = dict(previous.states) if previous is not None else {}

    def snapshot(epoch: int, model: LuGreMBNN) -> None:
        if epoch in keep:
            states[epoch] = _cpu_state(model)

    code, result = train_run(cfg, out, records=records, snapshot=snapshot, initial=initial)
    if code:
        raise _Stop(code)
    missing = sorted(e for e in keep if e not in states and e <= result.epochs)
    if missing:
        raise RuntimeError(f"train_network: no snapshot at epochs {missing}")
    return Trained(result, cfg, out, states)


class _Stop(Exception):
    """A training run that stopped with a non-zero exit code (diverged): reproduce exits with it."""

    def __init__(self, code: int):
        super().__init__(code)
        self.code = code


def _with_flag(cfg: ReproduceConfig, identify_plant: bool) -> ReproduceConfig:
    """``cfg`` with model.identify_plant = ``identify_plant`` (every network trained after the choice uses it)."""
    return dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, identify_plant=identify_plant))


def _budget(cfg: ReproduceConfig, name: str, lead: float, epochs: int, resume: bool) -> TrainConfig:
    """The TrainConfig of network ``name`` with input lead ``lead``, trained exactly ``epochs`` epochs."""
    tc = cfg.train_config(cfg.start_region if name == "start" else cfg.reverse_region)
    n = max(1, epochs)  # min_epochs = max_epochs: neither the threshold nor the plateau stops it earlier
    return dataclasses.replace(tc, region=dataclasses.replace(tc.region, max_epochs=n, min_epochs=n),
                               model=dataclasses.replace(tc.model, input_lead=lead), resume=resume)


# ----------------------------------------------------------------------------------------------
# the selection stages
# ----------------------------------------------------------------------------------------------
class Selection:
    """The validation set's choices, stage by stage (``SelectionConfig``), and what each candidate scored."""

    def __init__(self, cfg: ReproduceConfig):
        self.cfg, self.sel = cfg, cfg.selection
        self.validator = Validator(self.sel, cfg.plant, cfg.sensors, cfg.controller, cfg.phase)
        self.scores: dict[str, list[dict[str, Any]]] = {}
        self.blend = cfg.blend

    def _kind(self) -> str:
        return "mbnn_time" if self.blend.default == "time" else "mbnn_state"

    def pair_scores(self, start: Trained, reverse: Trained, pairs: list[tuple[int, int]],
                    label: str = "") -> list[dict[str, Any]]:
        """The validation score of each (start epoch, reversal epoch) pair with the current blend."""
        comp = mbnn_compensator(self._kind(), self.blend, self.cfg.plant)
        models_s = {e: start.model(e) for e in {p[0] for p in pairs}}
        models_r = {e: reverse.model(e) for e in {p[1] for p in pairs}}
        comps = {(es, er): (comp, pair_arrays(models_s[es], models_r[er])) for es, er in pairs}
        scores, phases = self.validator.scores(comps, by_phase=True)
        return [{"setting": f"{label}start {es}, reverse {er}", "start_epochs": es, "reverse_epochs": er,
                 "blend": self._blend_label(), "score": scores[(es, er)], "score_phases": phases[(es, er)]}
                for es, er in comps]

    def _blend_label(self, blend: BlendConfig | None = None) -> str:
        b = blend or self.blend
        return f"time, t1 {b.t1:g}, t2 {b.t2:g}" if b.default == "time" else "state"

    def blend_scores(self, start: LuGreMBNN, reverse: LuGreMBNN) -> list[dict[str, Any]]:
        """Every blend of the candidates (the time blend's (t1, t1 + ramp), the state blend) with the given
        networks (all in one batch per case)."""
        arrays = pair_arrays(start, reverse)
        comps = {}
        for default in dict.fromkeys(self.sel.blend_default):
            if default == "state":
                blend = dataclasses.replace(self.blend, default="state")
                comps[("state", blend.t1, blend.t2)] = (mbnn_compensator("mbnn_state", blend, self.cfg.plant), arrays)
                continue
            for t1 in self.sel.blend_t1:
                for ramp in self.sel.blend_ramp:
                    t2 = round(float(t1 + ramp), 9)
                    blend = dataclasses.replace(self.blend, default="time", t1=float(t1), t2=t2)
                    comps[("time", float(t1), t2)] = (mbnn_compensator("mbnn_time", blend, self.cfg.plant), arrays)
        scores, phases = self.validator.scores(comps, by_phase=True)
        rows = [{"setting": f"time, t1 {t1:g}, t2 {t2:g}" if d == "time" else "state", "blend_default": d,
                 "blend_t1": t1, "blend_t2": t2, "score": scores[(d, t1, t2)], "score_phases": phases[(d, t1, t2)]}
                for d, t1, t2 in comps]
        current = (self.blend.default, float(self.blend.t1), round(float(self.blend.t2), 9))
        keys = [(r["blend_default"], r["blend_t1"], r["blend_t2"]) for r in rows]
        ref = next((i for i, k in enumerate(keys) if k == current or (k[0] == "state" and current[0] == "state")), 0)
        return [rows[ref]] + rows[:ref] + rows[ref + 1:]  # the current blend first: the reference of ``choose``

    def joint(self, start: Trained, reverse: Trained, start_epochs: list[int], reverse_epochs: list[int],
              label: str = "", passes: int = 4, tune_blend: bool = True) -> tuple[dict[str, Any], list, list]:
        """Stages 2 and 3 by coordinate descent: the start network's epoch (the others held), the reversal
        network's epoch, the blend, in turns, from the largest epochs and ``self.blend``, each move only when
        ``choose`` finds a candidate better than the current one by more than the paired interval, until a whole
        pass changes nothing (at most ``passes``). Returns (the chosen row, every epoch row scored, the last blend rows) and
        leaves the chosen blend in ``self.blend``."""
        es, er = max(start_epochs), max(reverse_epochs)
        seen: dict[tuple, dict[str, Any]] = {}  # (es, er, blend) -> row
        blends_seen: dict[tuple, list[dict[str, Any]]] = {}  # (es, er, the current blend) -> blend_scores' rows
        epoch_rows: list[dict[str, Any]] = []
        blends: list[dict[str, Any]] = []

        def scored(pairs):
            todo = [p for p in pairs if (*p, self._blend_label()) not in seen]
            if todo:
                for row in self.pair_scores(start, reverse, todo, label):
                    seen[(row["start_epochs"], row["reverse_epochs"], row["blend"])] = row
                    epoch_rows.append(row)
            return [seen[(*p, self._blend_label())] for p in pairs]

        for _ in range(passes):
            before = (es, er, self._blend_label())
            rows = scored([(e, er) for e in start_epochs])
            es = choose(rows, [r["start_epochs"] for r in rows].index(es))["start_epochs"]
            rows = scored([(es, e) for e in reverse_epochs])
            er = choose(rows, [r["reverse_epochs"] for r in rows].index(er))["reverse_epochs"]
            if tune_blend:  # a last pass that changes nothing meets the rows of the pass before
                key = (es, er, self.blend.default, float(self.blend.t1), float(self.blend.t2))
                if key not in blends_seen:
                    blends_seen[key] = self.blend_scores(start.model(es), reverse.model(er))
                blends = blends_seen[key]
                chosen = choose(blends, 0)
                self.blend = dataclasses.replace(self.blend, default=chosen["blend_default"], t1=chosen["blend_t1"],
                                                 t2=chosen["blend_t2"])
            if (es, er, self._blend_label()) == before:
                break
        top = scored([(es, er)])[0]
        return ({**top, "blend_default": self.blend.default, "blend_t1": self.blend.t1, "blend_t2": self.blend.t2},
                epoch_rows, blends)


def _records(cfg: ReproduceConfig, loop, compensator=None, arrays=None) -> dict[str, tuple[Records, Records]]:
    out = {}
    for name in REGIONS:
        region = cfg.start_region if name == "start" else cfg.reverse_region
        out[name] = (record(loop, region, compensator=compensator, mbnn=arrays),
                     record(loop, region, heldout=True, compensator=compensator, mbnn=arrays))
    return out


def _union(a: Records, b: Records) -> Records:
    """Two record sets of the same length as one (batch axis; ``records.concat_records``, so a position-input
    model's x_meas stays aligned with the rest), b's labels marked as compensated."""
    return concat_records(a, dataclasses.replace(b, labels=[f"{s} (compensated)" for s in b.labels]))


def _selected_checkpoint(path: Path, trained: Trained, epoch: int) -> None:
    """The chosen snapshot as a checkpoint compensate.py, simulate.py and export.py read."""
    h = trained.result.history
    history = {**{k: (v[:epoch] if isinstance(v, list) else v) for k, v in h.items()}, "selected_epoch": epoch}
    save_checkpoint(path, trained.model(epoch), SimpleNamespace(state_dict=lambda: {}), dataclasses.asdict(trained.cfg),
                    trained.cfg, trained.result.nominal, epoch, history)


def main(cfg: ReproduceConfig, out: Path) -> int:
    try:
        return _main(cfg, out)
    except _Stop as stop:
        return stop.code


def _main(cfg: ReproduceConfig, out: Path) -> int:
    t0 = time.time()
    times: dict[str, float] = {}
    loop = cfg.plant.loop(cfg.sensors, cfg.controller)
    print(f"== recording the training commands on plant '{cfg.plant.name}' ({cfg.plant.simulated})")
    records = _records(cfg, loop)
    times["recording_s"] = time.time() - t0
    selection: dict[str, Any] = {}
    val_tables, val_scores = None, None
    blend = cfg.blend
    inputs = None  # the 'mbnn_inputs' pair, when cfg.inputs_variant() names one
    if not cfg.selection.enabled:
        if cfg.training.any_rounds:
            print(f"(training.rounds = {cfg.training.rounds}, tracking_rounds = {cfg.training.tracking_rounds} not "
                  "run: rounds are kept on the validation score, and selection.enabled=false)")
        trained = {}
        for name in REGIONS:
            region = cfg.start_region if name == "start" else cfg.reverse_region
            print(f"== training the '{name}' network -> {out / f'train_{name}'}")
            run = train_network(cfg.train_config(region), out / f"train_{name}", records[name], keep=set())
            run.states[run.result.epochs] = _cpu_state(run.result.model)
            trained[name] = run
        epochs = {name: trained[name].result.epochs for name in REGIONS}
        times["training_s"] = time.time() - t0 - times["recording_s"]
    else:
        sel = cfg.selection
        chooser = Selection(cfg)
        cap = cfg.max_epochs
        cands = {"start": _capped(sel.start_epochs, cap), "reverse": _capped(sel.reverse_epochs, cap)}
        leads = list(dict.fromkeys(float(x) for x in sel.input_lead))
        full = {name: max(cands[name]) for name in REGIONS}
        flags = list(dict.fromkeys(bool(f) for f in sel.identify_plant))
        if cfg.model.identify_plant in flags:  # the configured flag first: it is kept on a tie
            flags = [cfg.model.identify_plant] + [f for f in flags if f != cfg.model.identify_plant]
        cfg = _with_flag(cfg, flags[0])
        screened: dict[str, Trained] = {}  # the chosen screening's runs, which go on training
        if len(leads) > 1 or len(flags) > 1:  # stage 1: screening runs of lead_epochs, the best pair of each
            t1 = time.time()
            screen = {name: min(sel.lead_epochs, full[name]) for name in REGIONS}

            def screening(c: ReproduceConfig, lead: float, sub: Path, label: str):
                runs = {}
                for name in REGIONS:
                    print(f"== {label}: training the '{name}' network {screen[name]} epochs -> {sub / f'train_{name}'}")
                    keep = {e for e in cands[name] if e <= screen[name]} | {screen[name]}
                    runs[name] = train_network(_budget(c, name, lead, screen[name], False), sub / f"train_{name}",
                                               records[name], keep)
                chooser.blend = cfg.blend
                top, _, _ = chooser.joint(runs["start"], runs["reverse"], sorted(runs["start"].states),
                                          sorted(runs["reverse"].states))
                print(f"   {label}: validation score {top['score']:.4f} (epochs {top['start_epochs']} / "
                      f"{top['reverse_epochs']}, blend {top['blend']})")
                return runs, {"setting": label, "input_lead": lead, "identify_plant": c.model.identify_plant,
                              "score": top["score"], "score_phases": top["score_phases"],
                              "start_epochs": top["start_epochs"],
                              "reverse_epochs": top["reverse_epochs"], "blend": top["blend"],
                              "blend_default": top["blend_default"], "blend_t1": top["blend_t1"],
                              "blend_t2": top["blend_t2"]}

            candidates = {}  # setting -> (runs, row, dir)
            for lead in leads:
                sub = out / f"lead_{lead:g}"
                runs, row = screening(cfg, lead, sub, f"lead {lead:g}")
                candidates[row["setting"]] = (runs, row, sub)
            rows = [c[1] for c in candidates.values()]
            chooser.scores["input_lead"] = rows
            configured = float(cfg.model.input_lead)
            lead_row = choose(rows, leads.index(configured) if configured in leads else 0)
            lead = lead_row["input_lead"]
            flag_rows = [{**lead_row, "setting": f"identify_plant {str(flags[0]).lower()}"}]
            for flag in flags[1:]:
                sub = out / f"identify_plant_{str(flag).lower()}"
                runs, row = screening(_with_flag(cfg, flag), lead, sub, f"identify_plant {str(flag).lower()}")
                candidates[row["setting"]] = (runs, row, sub)
                flag_rows.append(row)
            chooser.scores["identify_plant"] = flag_rows
            chosen_row = choose(flag_rows, 0)
            cfg = _with_flag(cfg, chosen_row["identify_plant"])
            key = chosen_row["setting"] if chosen_row["setting"] in candidates else f"lead {lead:g}"
            runs, _, sub = candidates[key]
            for name in REGIONS:  # the chosen runs go on in train_<name>/ (the others stay where they are)
                shutil.move(str(runs[name].out), str(out / f"train_{name}"))
                runs[name].out = out / f"train_{name}"
                screened[name] = runs[name]
            sub.rmdir()
            chooser.blend = dataclasses.replace(cfg.blend, default=chosen_row["blend_default"],
                                                t1=chosen_row["blend_t1"], t2=chosen_row["blend_t2"])
            times["lead_screening_s"] = time.time() - t1
        else:
            lead = leads[0]
        print(f"== input lead {lead:g}: training both networks to epochs {full['start']} / {full['reverse']}")
        t1 = time.time()
        trained = {}
        for name in REGIONS:
            previous = screened.get(name)
            sub = previous.out if previous is not None else out / f"train_{name}"
            keep = set(cands[name])
            if previous is not None and previous.result.epochs >= full[name]:
                trained[name] = previous
                continue
            trained[name] = train_network(_budget(cfg, name, lead, full[name], previous is not None), sub,
                                          records[name], keep, previous=previous)
        times["training_s"] = time.time() - t1
        # stages 2 and 3: the epochs of both networks and the blend, by turns
        t1 = time.time()
        top, pairs, rows = chooser.joint(trained["start"], trained["reverse"], cands["start"], cands["reverse"])
        chooser.scores["epochs"], chooser.scores["blend"] = pairs, rows
        epochs = {"start": top["start_epochs"], "reverse": top["reverse_epochs"]}
        blend = chooser.blend
        print(f"== chosen on the validation set: epochs start {epochs['start']}, reverse {epochs['reverse']} "
              f"({len(pairs)} pairs), blend {top['blend']} ({len(rows)} candidates): score {top['score']:.4f} "
              f"({time.time() - t1:.0f} s)")
        times["selection_s"] = time.time() - t1
        score = {"score": top["score"], "score_phases": top["score_phases"]}
        # stage 4: rounds of learning from compensated records
        kept_round = 0
        if cfg.training.any_rounds:
            t1 = time.time()
            trained, epochs, kept_round, score = _rounds(cfg, chooser, loop, records, trained, epochs, lead, out,
                                                         score)
            blend = chooser.blend
            times["rounds_s"] = time.time() - t1
        chosen_inputs: list[str] = []
        inputs = None
        if cfg.inputs_variant():  # stage 5: the variant with model.inputs, through stages 2-4; the lower score is 'mbnn'
            t1 = time.time()
            variant = _inputs_variant(cfg, records, lead, blend, loop, out, chooser.validator)
            inputs = (variant["trained"]["start"].model(variant["epochs"]["start"]),
                      variant["trained"]["reverse"].model(variant["epochs"]["reverse"]))
            chooser.scores.update(variant["scores"])
            pair_rows = [
                {"setting": "velocity only", "inputs": [], "score": score["score"],
                 "score_phases": score["score_phases"], "rounds": kept_round},
                {"setting": f"inputs {cfg.inputs_variant()}", "inputs": cfg.inputs_variant(),
                 "score": variant["score"], "score_phases": variant["score_phases"], "rounds": variant["rounds"]}]
            chooser.scores["inputs"] = pair_rows
            print(f"== mbnn: velocity only {score['score']:.4f}, with inputs {cfg.inputs_variant()} "
                  f"{variant['score']:.4f} on the validation set")
            if choose(pair_rows, 0) is pair_rows[1]:
                chosen_inputs = cfg.inputs_variant()
                trained, epochs, blend, kept_round = (variant["trained"], variant["epochs"], variant["blend"],
                                                      variant["rounds"])
            times["inputs_variant_s"] = time.time() - t1
        if cfg.inputs_variant() and cfg.start_condition_candidates():  # the variant's start records
            conditions = {"chosen": StartConditions.of(variant["start_region"]).as_dict(),
                          "candidates": [StartConditions.of(cfg.start_region).as_dict()]
                          + cfg.start_condition_candidates()}
        else:
            conditions = None
        selection = {
            "rule": rule_text(sel, cfg.training, cfg.inputs_variant(), chooser.validator.phase.count,
                              bool(cfg.start_condition_candidates())),
            "chosen": {"input_lead": lead, "identify_plant": cfg.model.identify_plant, "start_epochs": epochs["start"], "reverse_epochs": epochs["reverse"],
                       "blend_default": blend.default, "blend_t1": blend.t1, "blend_t2": blend.t2,
                       "rounds": kept_round, "inputs": chosen_inputs,
                       **({"inputs_start_conditions": conditions["chosen"]} if conditions else {})},
            "candidates": {"input_lead": leads, "identify_plant": flags, "start_epochs": cands["start"], "reverse_epochs": cands["reverse"],
                           "blend_default": list(sel.blend_default), "blend_t1": list(sel.blend_t1),
                           "blend_t2": f"t1 + {list(sel.blend_ramp)}",
                           "rounds": f"0 .. {cfg.training.rounds} ({cfg.training.round_data}, epochs "
                                     f"{_capped(cfg.training.round_epochs, cap)} in each), then "
                                     f"{cfg.training.tracking_rounds} tracking (steps "
                                     f"{sorted(set(cfg.training.tracking_steps))} in each)",
                           "inputs": [[]] + ([cfg.inputs_variant()] if cfg.inputs_variant() else []),
                           **({"inputs_start_conditions": conditions["candidates"]} if conditions else {})},
            "hand_picked": HAND_PICKED,
            "scores": chooser.scores,
            "validation_evaluations": chooser.validator.evaluations,
        }
    if not cfg.selection.enabled and cfg.inputs_variant():
        variant = _inputs_variant(cfg, records, float(trained["start"].cfg.model.input_lead), blend, loop, out)
        inputs = (variant["trained"]["start"].model(variant["epochs"]["start"]),
                  variant["trained"]["reverse"].model(variant["epochs"]["reverse"]))
    models = {name: trained[name].model(epochs[name]) for name in REGIONS}
    priors = [identified_prior(models[name], trained[name].result.init_report, cfg.plant.nominal.friction)
              for name in REGIONS]
    nets = Networks(models["start"], models["reverse"], tuple(priors) if all(p is not None for p in priors) else None,
                    inputs)
    for name in REGIONS:
        _selected_checkpoint(out / f"selected_{name}.pt", trained[name], epochs[name])
    if cfg.selection.enabled:
        comps = lineup(blend, cfg.plant, nets)
        val_tables, val_scores, val_by_phase = chooser.validator.tables(comps, cfg.plant.name)
    print("== compensation (Tables 2-5, the test) with the chosen settings")
    t1 = time.time()
    ccfg = cfg.compensate_config(str(out / "selected_start.pt"), str(out / "selected_reverse.pt"), blend)
    results, case_runs = evaluate(ccfg, nets)
    times["compensation_s"] = time.time() - t1
    if selection:
        results["selection"] = selection
        results["validation"] = {"cases": val_tables, "scores": val_scores, "scores_by_phase": val_by_phase,
                                 "phases": chooser.validator.phase.count,
                                 "offsets_blu": [float(f) for f in chooser.validator.fractions],
                                 "windows_s": {k: {r: list(w) for r, w in c.regions.items()}
                                               for k, c in cfg.selection.cases.items()},
                                 "score_rule": f"mean over the regions, {list(cfg.selection.indices)} and "
                                               f"{chooser.validator.phase.count} encoder phases of E / E_none",
                                 "plant": cfg.plant.name}
    write_outputs(ccfg, out, results, case_runs, progress=False)
    summary: dict[str, Any] = {
        "training": {name: trained[name].metrics(epochs[name]) for name in REGIONS},
        "plant": cfg.plant.name, "selection": selection or None,
        "validation_scores": val_scores, "reductions_percent": {}, "wall_time_s": None, "stage_times_s": times}
    shown = [k for k in ("mbnn", "identified_lugre", "mbnn_inputs", "oracle", "oracle_lead", "true_friction")
             if k in results["compensators"]]
    for case, data in results["cases"].items():
        for region, comp in data["regions"].items():
            summary["reductions_percent"][f"{case}/{region}"] = {
                k: {name: dict(zip(("mean", "ci95"), cell_reduction(comp, name, k))) for name in shown}
                for k in ("emax", "erms")}
    summary["wall_time_s"] = time.time() - t0
    write_text(out / "summary.json", json.dumps(summary, indent=2))
    _print_summary(summary, results)
    print(f"total {summary['wall_time_s']:.0f} s; everything is in {out}")
    return 0


def _rounds(cfg, chooser: Selection, loop, records, trained, epochs, lead, out, score: dict, sub: str = ""):
    """Stage 4 (``RoundsConfig``) from networks of validation score ``score`` ({"score", "score_phases"}): a round
    is kept when ``choose`` prefers it to the last kept one (better by more than the paired interval), and the
    rounds stop at the first that is not. Returns the kept networks' runs, their epochs, the number of rounds kept
    and its score ({"score", "score_phases"}; ``chooser.blend``: the kept round's blend). The rounds' runs go to
    ``out/<sub>round_<r>/``."""
    rc = cfg.training
    cands = {name: _capped(rc.round_epochs, cfg.max_epochs) for name in REGIONS}  # each round's epoch candidates
    current = {"trained": trained, "epochs": epochs, "blend": chooser.blend}
    rows = [{"setting": "0 rounds", "round": 0, "score": score["score"], "score_phases": score["score_phases"],
             "start_epochs": epochs["start"], "reverse_epochs": epochs["reverse"]}]
    data = {name: records[name] for name in REGIONS}
    kept = 0
    for r in range(1, rc.rounds + 1):
        t0 = time.time()
        models = {name: current["trained"][name].model(current["epochs"][name]) for name in REGIONS}
        comp = mbnn_compensator("mbnn_time" if current["blend"].default == "time" else "mbnn_state", current["blend"],
                                cfg.plant)
        print(f"== round {r}: recording the training commands with the MBNN in the loop")
        new = _records(cfg, loop, comp, pair_arrays(models["start"], models["reverse"]))
        if rc.round_data == "union":
            data = {name: (_union(data[name][0], new[name][0]), _union(data[name][1], new[name][1]))
                    for name in REGIONS}
        else:
            data = new
        runs = {}
        for name in REGIONS:
            prev = current["trained"][name]
            initial = dataclasses.replace(prev.result, model=models[name])
            run_dir = out / f"{sub}round_{r}" / f"train_{name}"
            print(f"== round {r}: training the '{name}' network on {data[name][0].u.shape[0]} records -> {run_dir}")
            runs[name] = train_network(_budget(cfg, name, lead, max(cands[name]), False), run_dir, data[name],
                                       set(cands[name]), initial=initial)
        chooser.blend = current["blend"]
        top, pairs, _ = chooser.joint(runs["start"], runs["reverse"], cands["start"], cands["reverse"],
                                      label=f"round {r}: ")
        chooser.scores.setdefault(f"{sub}round_epochs", []).extend(pairs)
        rows.append({"setting": f"{r} rounds", "round": r, "score": top["score"], "score_phases": top["score_phases"],
                     "start_epochs": top["start_epochs"], "reverse_epochs": top["reverse_epochs"],
                     "blend": top["blend"], "objective": "paper"})
        print(f"   round {r}: validation score {top['score']:.4f} (epochs {top['start_epochs']} / "
              f"{top['reverse_epochs']}, blend {top['blend']}; before {rows[kept]['score']:.4f}; "
              f"{time.time() - t0:.0f} s)")
        pair = [rows[kept], rows[-1]]
        if choose(pair, 0) is not rows[-1]:
            break  # the validation error did not fall by more than its interval
        kept = r
        current = {"trained": runs, "epochs": {"start": top["start_epochs"], "reverse": top["reverse_epochs"]},
                   "blend": chooser.blend}
    for _ in range(rc.tracking_rounds):
        r = len(rows)  # this round's number (after every eq 25 round run, kept or not)
        if not _tracking_round(cfg, chooser, loop, current, rows, kept, out / f"{sub}round_{r}", r, sub):
            break
        kept = r
    chooser.scores[f"{sub}rounds"] = rows
    chooser.blend = current["blend"]
    print(f"== rounds kept: {kept} of {len(rows) - 1} run")
    return current["trained"], current["epochs"], kept, {"score": rows[kept]["score"],
                                                         "score_phases": rows[kept]["score_phases"]}


def _tracking_round(cfg, chooser: Selection, loop, current: dict, rows: list, kept: int, out: Path, r: int,
                    sub: str = "") -> bool:
    """One round of ``RoundsConfig.tracking_rounds``: the start region's commands recorded with the current pair
    and blend, the start network fitted to the tracking error (``learning.tracking.fit_tracking``, snapshots at
    ``tracking_steps``; run directory ``out/train_start/``: metrics.json), the pair (the reversal network as it
    is) and blend chosen on the validation score. Appends the round's row to ``rows``; when ``choose`` prefers it
    to ``rows[kept]``, updates ``current`` and returns True."""
    from ..learning.tracking import fit_tracking, tracking_records

    rc, t0 = cfg.training, time.time()
    start, reverse = (current["trained"][n] for n in REGIONS)
    model = start.model(current["epochs"]["start"])
    chooser.blend = current["blend"]
    comp = mbnn_compensator(chooser._kind(), chooser.blend, cfg.plant)
    arrays = pair_arrays(model, reverse.model(current["epochs"]["reverse"]))
    print(f"== round {r}: recording the start commands with the MBNN in the loop; the start network fits their "
          f"tracking error -> {out / 'train_start'}")
    rec = tracking_records(loop, cfg.start_region, comp, arrays)
    held = tracking_records(loop, cfg.start_region, comp, arrays, heldout=True)
    steps = sorted({int(s) for s in rc.tracking_steps})
    states: dict[int, dict] = {}

    def snapshot(k: int, m: LuGreMBNN) -> None:
        if k in steps:
            states[k] = _cpu_state(m)

    hist = fit_tracking(model, loop, rec, max(steps), rc.tracking_window_s, snapshot, heldout=held)
    run_dir = out / "train_start"
    run_dir.mkdir(parents=True, exist_ok=True)
    history = {**hist, "objective": "tracking", "init_report": start.result.history.get("init_report")}
    metrics = {**json.loads((start.out / "metrics.json").read_text()), "objective": "tracking",
               "initial_cost": hist["initial_cost"], "cost": hist["cost"][-1] if hist["cost"] else hist["initial_cost"],
               "heldout_cost": hist["heldout_cost"][-1] if hist["cost"] else hist["initial_heldout_cost"],
               "epochs": max(steps), "stop_reason": "max_epochs", "wall_time_s": time.time() - t0,
               "tracking_window_s": rc.tracking_window_s,
               "units": "cost, heldout_cost, initial_cost: (mm/s)^2, 1/2 mean (v_ref - v_meas)^2 of the compensated "
                        "loop to first order in the network (learning.tracking), over tracking_window_s; epochs: "
                        "Levenberg-Marquardt steps"}
    write_text(run_dir / "metrics.json", json.dumps(metrics, indent=2))
    fitted = Trained(dataclasses.replace(start.result, model=model, history=history), start.cfg, run_dir, states)
    top, pairs, _ = chooser.joint(fitted, reverse, steps, [current["epochs"]["reverse"]], label=f"round {r}: ")
    chooser.scores.setdefault(f"{sub}round_epochs", []).extend(pairs)
    rows.append({"setting": f"{r} rounds (tracking)", "round": r, "score": top["score"],
                 "score_phases": top["score_phases"], "start_epochs": top["start_epochs"],
                 "reverse_epochs": top["reverse_epochs"], "blend": top["blend"], "objective": "tracking",
                 "tracking_cost": [hist["initial_cost"], *hist["cost"]]})
    print(f"   round {r}: tracking cost {hist['initial_cost']:.4f} -> "
          f"{' -> '.join(f'{c:.4f}' for c in hist['cost'])} (mm/s)^2; validation score {top['score']:.4f} (steps "
          f"{top['start_epochs']}, blend {top['blend']}; before {rows[kept]['score']:.4f}; {time.time() - t0:.0f} s)")
    if choose([rows[kept], rows[-1]], 0) is not rows[-1]:
        return False
    current.update(trained={"start": fitted, "reverse": reverse}, blend=chooser.blend,
                   epochs={"start": top["start_epochs"], "reverse": top["reverse_epochs"]})
    return True


def _inputs_variant(cfg: ReproduceConfig, records, lead: float, blend: BlendConfig, loop, out: Path,
                   validator: Optional[Validator] = None) -> dict[str, Any]:
    """The 'mbnn_inputs' pair: both networks with model.inputs = ``cfg.inputs_variant()`` and the chosen lead.
    With the selection, stages 2-4 as for the velocity-only pair (epochs and blend from ``blend``, then the rounds;
    runs in ``inputs_train_<name>/`` and ``inputs_round_<r>/``), the start network's records first chosen among
    the start conditions (``_start_conditions``, when ``start_condition_candidates()`` names any); without it the
    configured budgets. Returns the runs, the epochs, the blend, the rounds kept, the validation score (None
    without the selection) and the start region its start network trained on."""
    sel = cfg.selection
    variant = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, inputs=cfg.inputs_variant()))
    chooser = Selection(variant)
    if validator is not None:
        chooser.validator = validator  # the same set (and its count of evaluations)
    chooser.blend = blend
    runs = {}
    for name in ("reverse", "start"):  # the reversal network first: the start conditions' screen pairs with it
        sub = out / f"inputs_train_{name}"
        region = cfg.start_region if name == "start" else cfg.reverse_region
        previous = None
        if sel.enabled:
            cands = _capped(sel.start_epochs if name == "start" else sel.reverse_epochs, cfg.max_epochs)
            if name == "start" and variant.start_condition_candidates():
                previous, records, variant = _start_conditions(variant, records, lead, runs["reverse"], chooser,
                                                               loop, out, cands)
            tc, keep = _budget(variant, name, lead, max(cands), previous is not None), set(cands)
        else:
            tc, keep = dataclasses.replace(variant.train_config(region)), set()
        print(f"== mbnn_inputs ({', '.join(cfg.inputs_variant())}): training the '{name}' network -> {sub}")
        runs[name] = train_network(tc, sub, records[name], keep, previous=previous)
        if not keep:
            runs[name].states[runs[name].result.epochs] = _cpu_state(runs[name].result.model)
    if not sel.enabled:
        return {"trained": runs, "epochs": {name: runs[name].result.epochs for name in REGIONS}, "blend": blend,
                "rounds": 0, "score": None, "score_phases": None}
    top, pairs, rows = chooser.joint(runs["start"], runs["reverse"], sorted(runs["start"].states),
                                     sorted(runs["reverse"].states), label="inputs: ")
    chooser.scores["inputs_epochs"], chooser.scores["inputs_blend"] = pairs, rows
    epochs = {"start": top["start_epochs"], "reverse": top["reverse_epochs"]}
    score, kept = {"score": top["score"], "score_phases": top["score_phases"]}, 0
    if cfg.training.any_rounds:
        runs, epochs, kept, score = _rounds(variant, chooser, loop, records, runs, epochs, lead, out, score,
                                            sub="inputs_")
    return {"trained": runs, "epochs": epochs, "blend": chooser.blend, "rounds": kept, "score": score["score"],
            "score_phases": score["score_phases"], "scores": chooser.scores, "start_region": variant.start_region}


def _start_conditions(variant: ReproduceConfig, records, lead: float, reverse: Trained, chooser: Selection, loop,
                      out: Path, cands: list[int]):
    """The variant's start conditions, chosen on the validation set: for start_region's own (region.start_positions,
    region.dwell_s; the reference) and each of ``start_condition_candidates()``, the start network trains
    ``selection.lead_epochs`` epochs on records made that way, and the best of its snapshots is scored with the
    variant's reversal network at its last epoch and the current blend; ``choose`` keeps the reference unless another
    is better by more than the paired interval. Returns the chosen run (which goes on training in
    ``inputs_train_start/``), the records with the chosen start records and the variant with the chosen region."""
    screen = min(variant.selection.lead_epochs, max(cands))
    keep = {e for e in cands if e <= screen} | {screen}
    own = StartConditions.of(variant.start_region).as_dict()
    options = [own] + [c for c in variant.start_condition_candidates() if c != own]
    er = max(reverse.states)
    rows, tried = [], []
    for i, cond in enumerate(options):
        region = dataclasses.replace(variant.start_region, **cond)
        c = dataclasses.replace(variant, start_region=region)
        recs = records["start"] if i == 0 else (record(loop, region), record(loop, region, heldout=True))
        sub = out / f"inputs_start_conditions_{i}"
        label = f"start_positions {cond['start_positions']}, dwell_s {cond['dwell_s']}"
        print(f"== mbnn_inputs: the start network on {label}, {screen} epochs -> {sub}")
        run = train_network(_budget(c, "start", lead, screen, False), sub, recs, keep)
        top, _, _ = chooser.joint(run, reverse, sorted(keep), [er], label="inputs start conditions: ",
                                  tune_blend=False)
        print(f"   {label}: validation score {top['score']:.4f} (start epoch {top['start_epochs']})")
        rows.append({"setting": label, **cond, "score": top["score"], "score_phases": top["score_phases"],
                     "start_epochs": top["start_epochs"]})
        tried.append((run, recs, c))
    chooser.scores["inputs_start_conditions"] = rows
    k = rows.index(choose(rows, 0))
    run, recs, c = tried[k]
    shutil.move(str(run.out), str(out / "inputs_train_start"))  # the others stay where they are
    run.out = out / "inputs_train_start"
    return run, {**records, "start": recs}, c


def _print_summary(summary: dict, results: dict) -> None:
    print("\n== summary")
    sel = summary.get("selection")
    if sel:
        print("chosen on the validation set: " + ", ".join(f"{k} = {v}" for k, v in sel["chosen"].items())
              + " (hand-picked before: " + ", ".join(f"{k} = {v}" for k, v in sel["hand_picked"].items()) + ")")
        vs = summary["validation_scores"]
        print("validation scores (E / E_none, lower is better): " + ", ".join(
            f"{k} {vs[k]:.4f}" for k in ("mbnn", "identified_lugre", "mbnn_inputs", "oracle", "oracle_lead",
                                         "true_friction") if k in vs))
    for name, m in summary["training"].items():
        if m.get("objective") == "tracking":  # its cost is the tracking error's, not eq 25's
            print(f"training {name:8s}: tracking error E = {m['cost']:.4g} (mm/s)^2 after {m['epochs']} of "
                  f"{m['trained_epochs']} Levenberg-Marquardt steps (a tracking round)")
            continue
        print(f"training {name:8s}: E = {m['cost']:.4g} (mm/s)^2 (threshold {m['threshold']:g}) at epoch "
              f"{m['epochs']} of {m['trained_epochs']}")
    print("test (Tables 2-5), reductions %:")
    print(f"{'case/region':22s} {'Emax: MBNN (identified, oracle, true)':>40s} {'Erms: MBNN (identified, oracle, true)':>40s}")
    for key, red in summary["reductions_percent"].items():
        cells = []
        for k in ("emax", "erms"):
            r = {name: v["mean"] for name, v in red[k].items()}
            cells.append(f"{r['mbnn']:6.1f}±{red[k]['mbnn']['ci95']:.1f} ({r.get('identified_lugre', float('nan')):5.1f}, "
                         f"{r['oracle']:5.1f}, {r['true_friction']:5.1f})")
        print(f"{key:22s} {cells[0]:>40s} {cells[1]:>40s}")
