"""The closed-loop validation set and the rules that choose reproduce.py's settings on it.

Tables 2-5 are the test: nothing is chosen by looking at them. Every choice
(the two networks' training epochs, ``model.input_lead``, the time blend's
t1 and t2, the number of rounds of learning from compensated records) is
made here, by code, on other commands (``SelectionConfig.cases``: other
amplitudes, frequencies and start times, a motion start of eq 42 outside the
training range, a mixed profile), with region windows like the tables'.

The score of a compensator at one encoder phase is the mean, over the validation
cases' regions and the indices in ``indices`` (E_max, E_rms), of its error
relative to no compensation at that phase (E / E_none): 1 is no better than
nothing, 0 is perfect; lower is better. Its score is the mean over the encoder
phases (``phase.count``, as the tables'), and two candidates are compared by the
paired difference of their per-phase scores: a stage keeps its reference (the
simpler or the configured candidate) unless another is better by more than the
95 % interval of that difference (``choose``).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np

from ..errors import require
from ..physics.loop import Compensator, Controller, PlantConfig
from ..physics.metrics import paired
from ..physics.sensors import Sensors
from .compensate import CaseConfig, CommandTerm, Entry, PhaseConfig, check_cases, run_cases

INDICES = ("emax", "erms")


def _validation_cases() -> dict[str, CaseConfig]:
    """Commands apart from Tables 2-5 (40 sin(pi t), 40 sin(0.4 pi t), 70 sin(2 pi t) mm/s from rest at t = 0)
    and from the training commands' families where they can be; windows [t0, t1) in s like the tables': the
    motion start up to the first velocity peak (at most 0.8 s), +-0.15 s around each reversal (+-0.08 s at 1.5 Hz).
    """
    return {
        # 30 mm/s at 0.75 Hz: peak at 0.333 s, reversals at 0.667 and 1.333 s
        "sine_30_0.75hz": CaseConfig("sine", 2.0, 0.0, {"start": [0.0, 0.33], "reversal_1": [0.52, 0.82],
                                                        "reversal_2": [1.18, 1.48]},
                                     amplitude_mm_s=30.0, frequency_hz=0.75),
        # 55 mm/s at 0.3 Hz: a slow, long motion start (peak at 0.833 s), reversal at 1.667 s
        "sine_55_0.3hz": CaseConfig("sine", 2.2, 0.0, {"start": [0.0, 0.8], "reversal": [1.52, 1.82]},
                                    amplitude_mm_s=55.0, frequency_hz=0.3),
        # 50 mm/s at 1.5 Hz: reversals every 0.333 s, the first before the time blend's t1
        "sine_50_1.5hz": CaseConfig("sine", 1.2, 0.0, {"start": [0.0, 0.16], "reversal_1": [0.25, 0.42],
                                                       "reversal_3": [0.92, 1.08]},
                                    amplitude_mm_s=50.0, frequency_hz=1.5),
        # eq 42 beyond the start network's training range (25-40 mm/s, m 2-9 1/s): 45 mm/s, m = 1.5 1/s
        "start_45_m1.5": CaseConfig("start", 1.2, 0.0, {"start": [0.0, 0.6]}, amplitude_mm_s=45.0, rate=1.5),
        # a late start: 40 mm/s at 0.6 Hz from t = 0.25 s (peak at 0.667 s, reversals at 1.083 and 1.917 s)
        "late_sine_40_0.6hz": CaseConfig("sine", 2.2, 0.25, {"start": [0.25, 0.65], "reversal_1": [0.93, 1.23],
                                                             "reversal_2": [1.77, 2.07]},
                                         amplitude_mm_s=40.0, frequency_hz=0.6),
        # mixed: a motion start to 20 mm/s (eq 42, m = 6 1/s) with 35 sin(2 pi (t - 0.8)) mm/s on top from
        # t = 0.8 s, which reverses the stage at 1.397 and 1.703 s
        "mixed_start_sine": CaseConfig("start", 2.0, 0.0, {"start": [0.0, 0.5], "reversal_1": [1.25, 1.55],
                                                           "reversal_2": [1.56, 1.85]},
                                       amplitude_mm_s=20.0, rate=6.0,
                                       plus=[CommandTerm("sine", 35.0, 1.0, None, 0.8)]),
    }


@dataclass
class SelectionConfig:
    """What reproduce.py chooses on the validation set, among which candidates, and how it scores them.

    The rule (``reproduce.main``), stage by stage, each on the validation score (lower is better), each keeping
    its reference candidate unless another is better by more than the paired interval (``choose``): the configured
    lead, identify_plant flag and blend, the largest epochs (the whole training), 0 rounds, the velocity-only pair:
    1. ``input_lead``: each lead's two networks train ``lead_epochs`` epochs on the same records; a lead scores the
       best pair of its snapshots at the epoch candidates up to ``lead_epochs`` (a lead needs a training each:
       keep the list short); then, at the chosen lead, ``identify_plant`` the same way (model.identify_plant:
       whether the identification fits the nominal plant's J and B beside the friction, or keeps them);
    2. the epochs: the chosen lead's trainings go on to the largest candidate; every pair (start epoch, reversal
       epoch) of ``start_epochs`` x ``reverse_epochs`` is scored (snapshots of the one run: epoch 0 is the
       identified analytic model before any training);
    3. the blend: for 'time' in ``blend_default`` every t1 of ``blend_t1`` with every t2 = t1 + ``blend_ramp``,
       for 'state' the state blend as configured (blend.*); the best becomes blend.default (and t1, t2);
    4. rounds (``training.rounds``, default 1): see ``RoundsConfig``.
    Each stage uses the choices of the stages before it and the configured settings of those after it.
    """

    enabled: bool = True  # false: the configured model.input_lead, blend.t1/t2 and region budgets, as before
    cases: dict[str, CaseConfig] = field(default_factory=_validation_cases)
    indices: list[str] = field(default_factory=lambda: list(INDICES))  # the indices the score averages
    # encoder phases of every validation score (phase.seed's stratified offsets); null: phase.count. 8 resolve the
    # candidates' paired differences (their per-phase scores move together); the tables need more for 2 % figures
    phase_count: Optional[int] = 8
    input_lead: list[float] = field(default_factory=lambda: [0.0, 0.5, 1.0])  # samples (model.input_lead)
    lead_epochs: int = 2  # the epochs each lead's networks train before the leads are compared
    # model.identify_plant candidates (screened like the leads, at the chosen lead): with effects the prior lacks
    # the joint fit can trade friction for damping (realistic start records: Fc -> 0, B x 4), which the closed
    # loop shows and the eq 25 cost does not
    identify_plant: list[bool] = field(default_factory=lambda: [True, False])
    start_epochs: list[int] = field(default_factory=lambda: [0, 1, 2, 5, 10, 20, 30])
    reverse_epochs: list[int] = field(default_factory=lambda: [0, 1, 2, 5, 10, 20])
    # which blend 'mbnn' is (blend.default): 'time' (the paper's eqs 39-40) and/or 'state' (the reversal network
    # ramped in once |v_meas| leaves the motion start, whatever the time: docs/results.md, the blends)
    blend_default: list[str] = field(default_factory=lambda: ["time", "state"])
    blend_t1: list[float] = field(default_factory=lambda: [0.2, 0.3, 0.4, 0.5, 0.6])  # s
    blend_ramp: list[float] = field(default_factory=lambda: [0.1, 0.2, 0.4])  # s, t2 - t1

    def validate(self, plant: PlantConfig, path: str = "selection") -> "SelectionConfig":
        require(len(self.cases) >= 1, f"{path}.cases", "at least one validation case")
        for name, case in self.cases.items():
            require(len(case.regions) >= 1, f"{path}.cases.{name}.regions", "at least one region window")
        check_cases(self.cases, plant, f"{path}.cases")
        require(len(self.indices) >= 1 and all(k in INDICES for k in self.indices), f"{path}.indices",
                f"a non-empty list of {', '.join(INDICES)}", list(self.indices))
        if self.phase_count is not None:
            n = self.phase_count
            require(isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= 1024, f"{path}.phase_count",
                    "an integer in [1, 1024], or null (phase.count)", n)
        require(len(self.input_lead) >= 1, f"{path}.input_lead", "a non-empty list")
        for i, lead in enumerate(self.input_lead):
            require(math.isfinite(lead) and 0 <= lead <= 4, f"{path}.input_lead.{i}", "in [0, 4] samples", lead)
        require(self.lead_epochs >= 0, f"{path}.lead_epochs", ">= 0", self.lead_epochs)
        require(len(self.identify_plant) >= 1, f"{path}.identify_plant", "a non-empty list of true, false")
        for i, flag in enumerate(self.identify_plant):
            require(isinstance(flag, bool), f"{path}.identify_plant.{i}", "true or false", flag)
        for key in ("start_epochs", "reverse_epochs"):
            values = getattr(self, key)
            require(len(values) >= 1, f"{path}.{key}", "a non-empty list")
            for i, e in enumerate(values):
                require(int(e) == e and e >= 0, f"{path}.{key}.{i}", "an integer >= 0", e)
        require(len(self.blend_default) >= 1 and all(b in ("time", "state") for b in self.blend_default),
                f"{path}.blend_default", "a non-empty list of 'time', 'state'", list(self.blend_default))
        require(len(self.blend_t1) >= 1 and len(self.blend_ramp) >= 1, f"{path}.blend_t1",
                "non-empty lists blend_t1 and blend_ramp")
        for i, t1 in enumerate(self.blend_t1):
            require(math.isfinite(t1) and t1 >= 0, f"{path}.blend_t1.{i}", ">= 0 s", t1)
        for i, ramp in enumerate(self.blend_ramp):
            require(math.isfinite(ramp) and ramp > 0, f"{path}.blend_ramp.{i}", "> 0 s", ramp)
        return self


@dataclass
class RoundsConfig:
    """Learning from compensated records (``training.rounds``).

    A round records each region's training (and held-out) commands again with the current compensator in the
    loop (the selected MBNN pair, the selected blend), retrains both networks from their current weights on the
    new records alone (``round_data`` 'new') or on the union of every record so far ('union'), and takes the best
    pair of the new snapshots (``round_epochs`` for both networks; epoch 0 is the current pair) and blend on the
    validation score. Rounds stop when the score stops falling; the round with the lowest score is kept (0: none).
    Measured (docs/measurements.md): one round on the new records lowers the validation score by 22 %, a second by
    1.4 % more (less than the score's spread between two encoder phases), on the union by 3 % and 6 %; so the
    default is 1 round, 'new', its epochs up to 10 (round 1 chose 1 and 10 among 0-30 and 0-20). They need the
    validation set: with selection.enabled=false no round runs. The tracking rounds (``tracking_rounds``, after
    those; ``learning.tracking``) retrain the start network alone on the compensated loop's tracking error; on
    plant=realistic two are kept (validation 0.1418 -> 0.0879), on Table 1's plant none (docs/results.md).
    """

    rounds: int = 1
    round_data: str = "new"  # new | union
    round_epochs: list[int] = field(default_factory=lambda: [0, 1, 2, 5, 10])  # each round's snapshots, both nets
    # after those: rounds whose start network fits the compensated loop's tracking error (learning.tracking,
    # Levenberg-Marquardt; the reversal network held), each kept as the rounds are; tracking_steps: each one's
    # snapshots (LM steps; 0 = the round's starting network); tracking_window_s: the error's span from each
    # command's start (s; at most the records' length)
    tracking_rounds: int = 3
    tracking_steps: list[int] = field(default_factory=lambda: [0, 1, 2, 3, 5])
    tracking_window_s: float = 0.5

    @property
    def any_rounds(self) -> bool:
        """True when a round of either kind is to run (eq 25's or the tracking error's)."""
        return bool(self.rounds or self.tracking_rounds)

    def validate(self, path: str = "training") -> "RoundsConfig":
        require(isinstance(self.rounds, int) and self.rounds >= 0, f"{path}.rounds", ">= 0 (0: no rounds)",
                self.rounds)
        require(isinstance(self.tracking_rounds, int) and self.tracking_rounds >= 0, f"{path}.tracking_rounds",
                ">= 0 (0: none)", self.tracking_rounds)
        require(len(self.tracking_steps) >= 1, f"{path}.tracking_steps", "a non-empty list")
        for i, e in enumerate(self.tracking_steps):
            require(int(e) == e and e >= 0, f"{path}.tracking_steps.{i}", "an integer >= 0", e)
        require(math.isfinite(self.tracking_window_s) and self.tracking_window_s > 0, f"{path}.tracking_window_s",
                "> 0 s", self.tracking_window_s)
        require(self.round_data in ("union", "new"), f"{path}.round_data", "one of 'new', 'union'", self.round_data)
        require(len(self.round_epochs) >= 1, f"{path}.round_epochs", "a non-empty list")
        for i, e in enumerate(self.round_epochs):
            require(int(e) == e and e >= 0, f"{path}.round_epochs.{i}", "an integer >= 0", e)
        return self


def score_of(tables: dict, names: list[str], indices: list[str], none_tables: dict) -> dict[str, list[float]]:
    """Each compensator's score at every encoder phase: the mean over cases, regions and ``indices`` of E / E_none,
    the phase's E against the phase's E_none ({name: [score at phase j]})."""
    out = {}
    for name in names:
        ratios = [np.asarray(data["regions"][region][name][f"{k}_phases"])
                  / np.asarray(none_tables[case]["regions"][region]["none"][f"{k}_phases"])
                  for case, data in tables.items() for region in data["regions"] for k in indices]
        out[name] = [float(v) for v in np.mean(ratios, axis=0)]
    return out


class Validator:
    """Scores compensators on the validation set at the encoder phases of ``phase`` ('none' run once)."""

    def __init__(self, sel: SelectionConfig, plant: PlantConfig, sensors: Sensors, controller: Controller,
                 phase: PhaseConfig | None = None):
        self.sel = sel
        phase = phase or PhaseConfig()
        self.phase = dataclasses.replace(phase, count=sel.phase_count or phase.count)
        self.fractions = self.phase.fractions()
        self.loop = plant.loop(sensors, controller)
        none = {"none": (Compensator("none"), None)}
        self.none = run_cases(self.loop, sel.cases, none, fractions=self.fractions)[0]
        self.evaluations = 0  # compensator runs scored, each at every phase (what the selection cost)

    def scores(self, comps: dict[str, Entry], by_phase: bool = False):
        """Each compensator's validation score (the mean over the encoder phases); with ``by_phase`` also each
        phase's own score ({name: [score at each phase]})."""
        names = list(comps)
        per_phase = score_of(run_cases(self.loop, self.sel.cases, comps, fractions=self.fractions)[0], names,
                             self.sel.indices, self.none)
        self.evaluations += len(names)
        mean = {name: float(np.mean(per_phase[name])) for name in names}
        return (mean, per_phase) if by_phase else mean

    def tables(self, comps: dict[str, Entry], plant_name: str = "") -> tuple[dict, dict, dict]:
        """The validation table: (results-style cases at every phase, scores, scores by phase)."""
        tables, _ = run_cases(self.loop, self.sel.cases, comps, plant_name, self.fractions)
        per_phase = score_of(tables, list(comps), self.sel.indices, self.none)
        return tables, {k: float(np.mean(v)) for k, v in per_phase.items()}, per_phase


def best(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The row with the lowest finite score (the first of equal ones)."""
    finite = [r for r in rows if math.isfinite(r["score"])]
    return min(finite or rows, key=lambda r: r["score"])


def choose(rows: list[dict[str, Any]], reference: int = 0) -> dict[str, Any]:
    """The selection rule: ``rows[reference]`` (the simpler or configured candidate) unless the lowest-scoring row is
    better than it by more than the 95 % t-interval of the paired per-phase difference (``score_phases``).

    Every row gets ``diff_vs_reference`` and ``diff_ci95`` (its mean score minus the reference's, paired over the
    phases; negative: better) and ``significant`` (its interval lies wholly below 0). Returns the chosen row.
    """
    ref = rows[reference]
    for r in rows:
        if "score_phases" in r and "score_phases" in ref:
            d, hw = paired(r["score_phases"], ref["score_phases"])
        else:
            d, hw = r["score"] - ref["score"], float("nan")
        r["diff_vs_reference"], r["diff_ci95"] = d, hw
        r["significant"] = bool(math.isfinite(d) and math.isfinite(hw) and d + hw < 0)
    top = best(rows)
    if top is ref or not math.isfinite(ref["score"]):
        return top
    return top if top["significant"] else ref


def simplest_unbeaten(rows: list[dict[str, Any]]) -> int:
    """The index of the first row (rows listed simplest first) that no other row beats by more than the 95 %
    t-interval of the paired per-phase difference (``choose``'s ``significant`` with that row as the reference):
    "the simpler unless another is better beyond the interval", for any number of rows. The best-scoring row is
    beaten by none (its differences are >= 0), so a finite row is always found. Rows of non-finite score are
    skipped. Every row is left with its difference to the chosen one."""
    for i, r in enumerate(rows):
        if not math.isfinite(r["score"]):
            continue
        choose(rows, i)
        if not any(x["significant"] for x in rows):
            return i
    i = rows.index(best(rows))
    choose(rows, i)
    return i


RULE = ("each stage keeps its reference candidate (the configured or simpler one, listed first) unless the candidate "
        "with the lowest validation score (mean over the validation cases' regions, the indices {indices} and "
        "{phases} encoder phases of E / E_none) is lower by more than the 95 % t-interval of the paired per-phase "
        "difference: "
        "1. model.input_lead among {leads} after {lead_epochs} epochs of both networks (the best pair of snapshots), "
        "then model.identify_plant among {flags} at the chosen lead, the same way; "
        "2. the epochs of the chosen lead's networks, every pair of start {start} x reversal {reverse} (snapshots of "
        "one run each; 0 = the identified analytic model); 3. the blend among {blends} (time: t1 in {t1}, "
        "t2 = t1 + {ramp}); "
        "4. training rounds on compensated records, up to training.rounds = {rounds} ({data}; epochs {round_epochs} "
        "in each), then up to training.tracking_rounds = {tracking} rounds of the start network on the compensated "
        "loop's tracking error (Levenberg-Marquardt steps {tracking_steps} in each), stopping when the score stops "
        "falling{inputs}")


def rule_text(sel: SelectionConfig, rounds: RoundsConfig, inputs: list[str] | None = None, phases: int = 8,
              start_conditions: bool = False) -> str:
    more = (f"; 5. the inputs: a pair with model.inputs = {list(inputs)} through stages 2-4 from the chosen lead and "
            "blend" + (" (its start network's records first: start_region's start conditions or each of "
                       "start_conditions, after lead_epochs epochs with that pair's reversal network)"
                       if start_conditions else "")
            + "; 'mbnn' is the lower-scoring of the velocity-only and that pair") if inputs else ""
    return RULE.format(inputs=more, indices=list(sel.indices), phases=phases, leads=list(sel.input_lead),
                       lead_epochs=sel.lead_epochs, flags=[bool(f) for f in sel.identify_plant], start=list(sel.start_epochs), reverse=list(sel.reverse_epochs),
                       t1=list(sel.blend_t1), ramp=list(sel.blend_ramp), blends=list(sel.blend_default), rounds=rounds.rounds, data=rounds.round_data,
                       round_epochs=list(rounds.round_epochs), tracking=rounds.tracking_rounds,
                       tracking_steps=list(rounds.tracking_steps))
