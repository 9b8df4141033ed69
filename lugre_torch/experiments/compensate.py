"""Closed-loop compensation (Fig. 6) and the paper's Tables 2-5 (``scripts/compensate.py``).

Both trained networks run step by step on the measured velocity inside the
2 kHz loop (the compiled kernel); their estimates are blended by time
(eqs 39-40) or by the motion's state, and added to the control force. Every
compensator of a case runs on the same loop, in one batch per set of
networks (the MBNN, its identified analytic prior alone, an optional
variant). Every figure is a mean over ``phase.count`` encoder phases (the
count grid shifted by stratified fractions of one count, all phases of all
compensators of a network set in one batch of the compiled loop), with the
95 % t-interval of that mean: the loop reacts to single encoder counts, so one
trajectory is one draw.
"""
from __future__ import annotations

import dataclasses
import math
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np

from ..files import write_text
from ..errors import require
from ..learning.mbnn import LuGreMBNN, pair_arrays
from ..physics.commands import (EVALUATION_COMMANDS, Command, check_sampling, check_start_position,
                                command_frequency_hz, make_command, time_grid)
from ..physics.loop import (CLOSED_LOOP_BYTES_PER_SAMPLE, ClosedLoopResult, Compensator, Controller, Loop, MBNNArrays,
                            PlantConfig, run_closed_loop)
from ..physics.metrics import indices, phase_cell
from ..physics.sensors import Sensors
from .baselines import (SIMPLE_COMPENSATORS, BlendConfig, baseline_compensator, identified_arrays, identified_prior,
                        mbnn_compensator)

BASELINES = SIMPLE_COMPENSATORS  # the model-based baselines (baselines.baseline_compensator)
MBNN_KINDS = ("mbnn_start", "mbnn_reverse", "mbnn_time", "mbnn_state")
CASE_COMMANDS = (*EVALUATION_COMMANDS, "sine", "start")  # what a case's command (and each added term) may be


@dataclass
class CommandTerm:
    """A command added to a case's own (a mixed profile): 'sine' (A sin(2 pi f (t - t0))) or 'start' (eq 42)."""

    command: str = "sine"
    amplitude_mm_s: Optional[float] = None  # mm/s (make_command's default 40)
    frequency_hz: Optional[float] = None  # 'sine' (default 1 Hz)
    rate: Optional[float] = None  # 1/s, 'start' (default 4)
    start_time: float = 0.0  # s


@dataclass
class CaseConfig:
    """One evaluation command and its region windows [t0, t1) in seconds.

    ``command``: an evaluation sinusoid by name (Tables 2-5), or 'sine' / 'start' with ``amplitude_mm_s``,
    ``frequency_hz`` / ``rate``; delayed by ``start_time`` (a standstill before it). ``plus``: further commands
    added to it (a mixed profile, e.g. a motion start to a cruise velocity with a sinusoid on top that reverses it).
    ``start_position``: where on the guide (m) the stage stands at t = 0 (Tables 2-5: 0).
    """

    command: str = "sin_pi"
    duration: float = 2.5
    start_time: float = 0.0
    regions: dict[str, list[float]] = field(default_factory=dict)
    amplitude_mm_s: Optional[float] = None
    frequency_hz: Optional[float] = None
    rate: Optional[float] = None
    plus: list[CommandTerm] = field(default_factory=list)
    start_position: float = 0.0  # m

    def validate(self, path: str, dt: float) -> "CaseConfig":
        require(math.isfinite(self.duration) and 0 < self.duration < 1e4, f"{path}.duration", "in (0, 1e4) s",
                self.duration)
        check_start_position(self.start_position, f"{path}.start_position")
        terms = [(path, self)] + [(f"{path}.plus.{i}", term) for i, term in enumerate(self.plus)]
        for where, term in terms:
            require(term.command in CASE_COMMANDS, f"{where}.command", f"one of {', '.join(CASE_COMMANDS)}",
                    term.command)
            require(math.isfinite(term.start_time) and 0 <= term.start_time < self.duration, f"{where}.start_time",
                    f"in [0, duration = {self.duration})", term.start_time)
            for key in ("amplitude_mm_s", "frequency_hz", "rate"):
                value = getattr(term, key)
                if value is not None:
                    require(math.isfinite(value) and 0 < value < 1e6, f"{where}.{key}", "> 0 and finite", value)
            if term.command == "sine":
                check_sampling(command_frequency_hz("sine", term.frequency_hz), dt, f"{where}.frequency_hz")
            else:
                check_sampling(command_frequency_hz(term.command), dt, "plant.dt")
        for region, win in self.regions.items():
            require(len(win) == 2 and 0 <= win[0] < win[1] <= self.duration, f"{path}.regions.{region}",
                    f"[t0, t1] with 0 <= t0 < t1 <= duration = {self.duration}", list(win))
        return self

    def make(self, dt: float) -> Command:
        """The case's command on its time grid: its own plus every added term (v, a and x add)."""
        t = time_grid(self.duration, dt)
        parts = [make_command(term.command, t, amplitude_mm_s=term.amplitude_mm_s, rate=term.rate,
                              frequency_hz=term.frequency_hz, start_time=term.start_time)
                 for term in [self, *self.plus]]
        if len(parts) == 1:
            return parts[0]
        return Command(t, sum(p.v for p in parts), sum(p.a for p in parts), sum(p.x for p in parts),
                       " + ".join(p.label + (f" from {term.start_time:g} s" if term.start_time else "")
                                  for p, term in zip(parts, [self, *self.plus])))


def _default_cases() -> dict[str, CaseConfig]:
    """The commands of Tables 2-5 and their region windows [t0, t1) in s (eqs 43-44 are taken over these).

    table2_3: 40 sin(pi t) mm/s, reversals at 1 s and 2 s; table4: 40 sin(0.4 pi t) mm/s;
    table5: 70 sin(2 pi t) mm/s, reversals every 0.5 s.
    """
    return {
        "table2_3": CaseConfig("sin_pi", 2.5, 0.0, {"start": [0.0, 0.5], "reversal_1": [0.8, 1.2],
                                                     "reversal_2": [1.8, 2.2]}),
        "table4": CaseConfig("sin_0.4pi", 2.0, 0.0, {"start": [0.0, 1.0]}),
        "table5": CaseConfig("sin_2pi", 1.5, 0.0, {"reversal": [0.9, 1.1]}),
    }


@dataclass
class RobustnessConfig:
    enabled: bool = True
    mass_damping_error: float = 0.2  # relative error of the loop's nominal J and B (+-)
    velocity_noise_std: float = 1e-4  # m/s
    position_noise_std: float = 2e-8  # m
    late_start_time: float = 0.7  # s: a command that starts late (state blend vs time blend)

    def validate(self, path: str = "robustness") -> "RobustnessConfig":
        require(0 <= self.mass_damping_error < 1, f"{path}.mass_damping_error", "in [0, 1) (a relative error)",
                self.mass_damping_error)
        for key in ("velocity_noise_std", "position_noise_std", "late_start_time"):
            value = getattr(self, key)
            require(math.isfinite(value) and value >= 0, f"{path}.{key}", ">= 0", value)
        return self


MAX_PHASES = 1024  # phase.count's bound: the batch of one compiled call per case


def is_phase_count(value) -> bool:
    """An encoder phase count: an integer (not a bool) in [1, MAX_PHASES]."""
    return isinstance(value, int) and not isinstance(value, bool) and 1 <= value <= MAX_PHASES


@dataclass
class PhaseConfig:
    """The encoder phases every figure is averaged over: ``count`` stratified offsets (i + u_i) / count of one count
    (``sensors.position_offset`` = that fraction x sensors.blu, i = 0 .. count - 1, u_i uniform in [0, 1) drawn
    from ``seed``); count = 1: one run at offset 0."""

    count: int = 96  # the MBNN's Table 2-5 half-widths are then <= 1.6 % of their means, 1.9 % at 64 (docs/results.md)
    seed: int = 0

    def validate(self, path: str = "phase") -> "PhaseConfig":
        require(is_phase_count(self.count), f"{path}.count", f"an integer in [1, {MAX_PHASES}]", self.count)
        require(isinstance(self.seed, int) and not isinstance(self.seed, bool) and self.seed >= 0, f"{path}.seed",
                "an integer >= 0", self.seed)
        return self

    def fractions(self) -> np.ndarray:
        """The offsets as fractions of one count, (count,)."""
        if self.count == 1:
            return np.zeros(1)
        u = np.random.default_rng(self.seed).uniform(size=self.count)
        return (np.arange(self.count) + u) / self.count


@dataclass
class CompensateConfig:
    plant: PlantConfig = field(default_factory=PlantConfig)
    sensors: Sensors = field(default_factory=Sensors)
    controller: Controller = field(default_factory=Controller)
    start_checkpoint: str = ""
    reverse_checkpoint: str = ""
    blend: BlendConfig = field(default_factory=BlendConfig)
    cases: dict[str, CaseConfig] = field(default_factory=_default_cases)
    robustness: RobustnessConfig = field(default_factory=RobustnessConfig)
    phase: PhaseConfig = field(default_factory=PhaseConfig)
    plots: bool = True
    overwrite: bool = False  # allow a new run into a directory that holds a finished run's outputs

    def validate(self, checkpoints: bool = True) -> "CompensateConfig":
        if checkpoints:
            require(bool(self.start_checkpoint), "start_checkpoint", "a path to a region=start checkpoint.pt")
            require(bool(self.reverse_checkpoint), "reverse_checkpoint", "a path to a region=reverse checkpoint.pt")
        self.blend.validate()
        self.robustness.validate()
        self.phase.validate()
        check_cases(self.cases, self.plant, "cases", phases=self.phase.count)
        self.plant.loop(self.sensors, self.controller)
        return self


def check_cases(cases: dict[str, CaseConfig], plant: PlantConfig, path: str, rows: int | None = None,
                phases: int = 1) -> None:
    """Every case valid (``CaseConfig.validate``) and their closed-loop signals (``rows`` compensators at ``phases``
    encoder phases) within the memory budget."""
    for name, case in cases.items():
        case.validate(f"{path}.{name}", plant.dt)
    rows = (rows or len(BASELINES) + len(MBNN_KINDS) + 3) * phases
    seconds = max((case.duration for case in cases.values()), default=0.0) * rows
    plant.check_memory(seconds, CLOSED_LOOP_BYTES_PER_SAMPLE, path)


def load_pair(start_path: str, reverse_path: str, dt: float):
    """Both networks from their checkpoints (``networks.load_networks``: region and sample time checked, a
    ConfigError names the wrong argument)."""
    from .networks import load_networks

    nets = load_networks("time", start_path, reverse_path, dt)
    return nets[0].model, nets[1].model


@dataclass
class Networks:
    """The trained networks a comparison runs: the MBNN pair (motion start, reversal), the identified analytic LuGre
    of each (the kernel's prior vector, ``baselines.identified_prior``; None: no 'identified_lugre' column), and an
    optional variant pair ('mbnn_inputs': the MBNN with model.inputs)."""

    start: LuGreMBNN
    reverse: LuGreMBNN
    priors: Optional[tuple[np.ndarray, np.ndarray]] = None
    inputs: Optional[tuple[LuGreMBNN, LuGreMBNN]] = None

    @property
    def lead(self) -> float:
        """The input lead (samples) of the MBNN's nets: the one the 'oracle_lead' observer is given."""
        return float(self.start.cfg.input_lead)


def networks_from_checkpoints(start_path: str, reverse_path: str, plant: PlantConfig) -> Networks:
    """``Networks`` of two checkpoints, with the identified analytic LuGre each holds (prior or init report)."""
    from ..learning.checkpoint import load_checkpoint

    start, reverse = load_pair(start_path, reverse_path, plant.dt)
    priors = [identified_prior(m, load_checkpoint(Path(p)).get("history", {}).get("init_report"),
                               plant.nominal.friction) for m, p in ((start, start_path), (reverse, reverse_path))]
    return Networks(start, reverse, tuple(priors) if all(p is not None for p in priors) else None)


# a compensator of the comparison: its kernel compensator and the networks it runs on (None: none)
Entry = tuple[Compensator, Optional[MBNNArrays]]


def lineup(cfg_blend: BlendConfig, plant: PlantConfig, nets: Networks) -> dict[str, Entry]:
    """Every compensator of the comparison, by the name used in results.json, with the networks it runs on."""
    arrays = pair_arrays(nets.start, nets.reverse)
    out: dict[str, Entry] = {name: (baseline_compensator(name, plant, input_lead=nets.lead), None)
                             for name in BASELINES}
    for kind in MBNN_KINDS:
        out[kind] = (mbnn_compensator(kind, cfg_blend, plant), arrays)
    default = "mbnn_time" if cfg_blend.default == "time" else "mbnn_state"
    out["mbnn"] = out[default]
    if nets.priors is not None:
        out["identified_lugre"] = (out[default][0], identified_arrays(arrays, nets.priors))
    if nets.inputs is not None:
        out["mbnn_inputs"] = (out[default][0], pair_arrays(*nets.inputs))
    return out


def _stack(results: list[ClosedLoopResult], order: list[tuple[int, int]]) -> ClosedLoopResult:
    """One result of the rows ``order`` ((group, row in it), in output order) of several runs on one time grid."""
    fields = [f.name for f in dataclasses.fields(ClosedLoopResult) if f.name != "t"]
    return ClosedLoopResult(results[0].t, **{k: np.stack([getattr(results[g], k)[r] for g, r in order])
                                             for k in fields})


@dataclass
class CaseRun:
    """One case's closed-loop runs: row ``row(name, j)`` is compensator ``name`` at encoder phase j of ``phases``."""

    cmd: Command
    names: list[str]
    res: ClosedLoopResult
    phases: int = 1

    def row(self, name: str, phase: int = 0) -> int:
        return self.names.index(name) * self.phases + phase

    def rows(self, name: str) -> range:
        start = self.names.index(name) * self.phases
        return range(start, start + self.phases)


def run_case(loop: Loop, case: CaseConfig, comps: dict[str, Entry], fractions=None) -> CaseRun:
    """Run every compensator of ``comps`` on the case's command at the encoder phases ``fractions`` (of one count;
    default: one run at the loop's own offset): one batch per set of networks holding all its compensators at all
    phases, the compensators without networks in the first set's batch."""
    cmd = case.make(loop.dt)
    names = list(comps)
    offsets = (None if fractions is None
               else np.asarray(fractions, dtype=np.float64) * loop.sensors.blu + loop.sensors.position_offset)
    k = 1 if offsets is None else len(offsets)
    first = next((entry[1] for entry in comps.values() if entry[1] is not None), None)
    groups: dict[int, list[str]] = {}
    arrays_of: dict[int, Optional[MBNNArrays]] = {}
    for name in names:
        arrays = comps[name][1] if comps[name][1] is not None else first
        groups.setdefault(id(arrays), []).append(name)
        arrays_of[id(arrays)] = arrays
    results, where = [], {}
    for g, (key, members) in enumerate(groups.items()):
        n = len(members) * k
        rows = [comps[m][0] for m in members for _ in range(k)]
        offs = None if offsets is None else np.tile(offsets, len(members))
        results.append(run_closed_loop(loop, np.repeat(cmd.v[None], n, 0), np.repeat(cmd.a[None], n, 0),
                                       np.repeat(cmd.x[None], n, 0), rows, arrays_of[key], offs,
                                       x0=case.start_position))
        where.update({(name, j): (g, i * k + j) for i, name in enumerate(members) for j in range(k)})
    res = results[0] if len(results) == 1 else _stack(results, [where[(name, j)] for name in names for j in range(k)])
    return CaseRun(cmd, names, res, k)


def case_table(case: CaseConfig, run: CaseRun, plant: str = "") -> dict[str, Any]:
    """results.json's entry of a case: per region and compensator the phase means of emax and erms (mm/s), their
    95 % half-widths and the per-phase values (``metrics.phase_cell``)."""
    res, regions = run.res, {}
    for region, win in case.regions.items():
        regions[region] = {name: phase_cell([indices(res.t, res.v_ref[r], res.v[r], win) for r in run.rows(name)])
                           for name in run.names}
    return {"command": run.cmd.label, "plant": plant, "phases": run.phases, "regions": regions}


def run_cases(loop: Loop, cases: dict[str, CaseConfig], comps: dict[str, Entry], plant: str = "", fractions=None):
    """Every case at the encoder phases ``fractions``: (results["cases"] entries, the runs for the figures)."""
    tables, runs = {}, {}
    for name, case in cases.items():
        run = run_case(loop, case, comps, fractions)
        tables[name] = case_table(case, run, plant)
        runs[name] = run
    return tables, runs


def evaluate(cfg: CompensateConfig, nets: Networks, progress: bool = True) -> tuple[dict, dict]:
    """The comparison on ``cfg.cases`` (Tables 2-5 by default) at ``cfg.phase`` 's encoder phases: (results as
    results.json holds them, runs)."""
    say = print if progress else (lambda *a, **k: None)
    loop = cfg.plant.loop(cfg.sensors, cfg.controller)
    comps = lineup(cfg.blend, cfg.plant, nets)
    fractions = cfg.phase.fractions()
    results: dict[str, Any] = {"units": "emax, erms: mm/s (eqs 43-44 on the velocity tracking error); each the mean "
                                        "over the encoder phases, *_ci95 the half-width of its 95 % t-interval",
                               "plant": cfg.plant.name, "plant_simulated": cfg.plant.simulated,
                               "compensators": list(comps), "cases": {}, "windows_s": {},
                               "phases": {"count": cfg.phase.count, "seed": cfg.phase.seed,
                                          "offsets_blu": [float(f) for f in fractions], "blu_m": loop.sensors.blu},
                               "integrator": dataclasses.asdict(loop.integrator)}
    t0 = time.time()
    results["cases"], runs = run_cases(loop, cfg.cases, comps, cfg.plant.name, fractions)
    results["windows_s"] = {name: {k: list(v) for k, v in case.regions.items()} for name, case in cfg.cases.items()}
    results["wall_time_s"] = time.time() - t0
    say(f"compensation: {len(cfg.cases)} cases x {len(comps)} compensators x {len(fractions)} encoder phases in "
        f"{results['wall_time_s']:.1f} s")
    if cfg.robustness.enabled and "table2_3" in cfg.cases:
        results["robustness"] = robustness(cfg, loop, comps, fractions)
    return results, runs


def write_outputs(cfg: CompensateConfig, out: Path, results: dict, runs: dict, progress: bool = True) -> str:
    """results.json, results.md and (cfg.plots) fig11-14.png; returns the Markdown."""
    from ..report.tables import results_markdown

    write_text(out / "results.json", json.dumps(results, indent=2))
    md = results_markdown(results)
    write_text(out / "results.md", md)
    if cfg.plots:
        from ..report.plots import compensation_figures

        compensation_figures(runs, cfg.cases, out)
    if progress:
        print(md)
    return md


def main(cfg: CompensateConfig, out: Path) -> dict:
    nets = networks_from_checkpoints(cfg.start_checkpoint, cfg.reverse_checkpoint, cfg.plant)
    results, runs = evaluate(cfg, nets)
    write_outputs(cfg, out, results, runs)
    return results


def robustness(cfg: CompensateConfig, loop: Loop, comps: dict[str, Entry], fractions=None) -> dict[str, Any]:
    """The Table 2-3 case under perturbations of the loop (not of the trained networks), at the encoder phases
    ``fractions``."""
    rc, base = cfg.robustness, cfg.cases["table2_3"]
    keep = ["none", "oracle", "mbnn_time", "mbnn_state"]
    sub = {k: comps[k] for k in keep}
    variants = {}
    for sign, label in ((+1, "nominal_JB_plus"), (-1, "nominal_JB_minus")):
        f = 1 + sign * rc.mass_damping_error
        nominal = dataclasses.replace(loop.nominal, J=loop.nominal.J * f, B=loop.nominal.B * f)
        variants[label] = (dataclasses.replace(loop, nominal=nominal).validate(), base)
    noisy = dataclasses.replace(loop.sensors, quantization=True, velocity_noise_std=rc.velocity_noise_std,
                                position_noise_std=rc.position_noise_std)
    variants["noise"] = (dataclasses.replace(loop, sensors=noisy).validate(), base)
    late_regions = {k: [w[0] + rc.late_start_time, w[1] + rc.late_start_time] for k, w in base.regions.items()}
    late = dataclasses.replace(base, duration=base.duration + rc.late_start_time,
                               start_time=base.start_time + rc.late_start_time, regions=late_regions,
                               plus=[dataclasses.replace(t, start_time=t.start_time + rc.late_start_time)
                                     for t in base.plus])
    variants["late_start"] = (loop, late)
    out = {}
    for label, (lp, case) in variants.items():
        out[label] = case_table(case, run_case(lp, case, sub, fractions), cfg.plant.name)
    out["description"] = {
        "nominal_JB_plus": f"the loop's nominal J and B (controller design, feedforward) +{rc.mass_damping_error:.0%}",
        "nominal_JB_minus": f"the loop's nominal J and B -{rc.mass_damping_error:.0%}",
        "noise": f"quantization on, velocity noise {rc.velocity_noise_std * 1e3:g} mm/s and position noise "
                 f"{rc.position_noise_std * 1e6:g} um (std)",
        "late_start": f"the command starts at t = {rc.late_start_time:g} s (windows shifted)",
    }
    return out
