"""The body of ``scripts/train.py``: ``learning.fit`` plus the run directory's files.

Writes into the Hydra run directory: checkpoint.pt (by ``fit``), metrics.json,
cost.png, friction_heldout.png and TensorBoard events under tb/ (the scalars
per epoch, and under tb/hparams the run's hyperparameters with its final
metrics for TensorBoard's HParams tab: ``tensorboard --logdir SWEEP_DIR``
compares every job of a sweep).
On a recorded log (``data`` a file config) also windows.png, the region's windows over the log.
"""
from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np
import torch
from omegaconf import OmegaConf

from ..errors import require
from ..files import write_text
from ..learning.checkpoint import CHECKPOINT
from ..learning.fit import FitResult, TrainConfig, fit
from ..learning.mbnn import MBNNConfig
from ..learning.objective import floor_cost, nominal_response


def hparams(cfg: TrainConfig) -> dict:
    """The run's hyperparameters as HParams wants them (str, bool, int or float; lists as str)."""
    out: dict = {"seed": cfg.seed, "method": cfg.method, "threads": cfg.threads or 0}
    for prefix, sub in (("region", cfg.region), ("model", cfg.model), ("optim", cfg.optim)):
        for key, val in asdict(sub).items():
            if isinstance(val, (bool, int, float, str)):
                out[f"{prefix}.{key}"] = val
            elif val is None:
                out[f"{prefix}.{key}"] = "null"
            elif isinstance(val, (list, tuple)) and all(isinstance(v, (int, float, str)) for v in val):
                out[f"{prefix}.{key}"] = str(list(val))
    return out


# keys of data.model_candidates that set a data field rather than a model field (the regularisation of the log)
DATA_CANDIDATE_KEYS = ("anchors",)


def candidate_configs(cfg: TrainConfig) -> list[TrainConfig]:
    """cfg with each of data.model_candidates (model fields, or ``anchors``: data.anchors) over cfg.model, each
    validated; ConfigError naming the candidate on a field the model config lacks or a bad value."""
    out = []
    names = {f.name for f in fields(MBNNConfig)}
    for i, cand in enumerate(cfg.data.model_candidates):
        path = f"data.model_candidates[{i}]"
        for key in cand:
            require(key in names or key in DATA_CANDIDATE_KEYS, path,
                    f"fields of the model config or {', '.join(DATA_CANDIDATE_KEYS)} (unknown: {key!r})", dict(cand))
        over = {k: list(v) if isinstance(v, (list, tuple)) else v for k, v in cand.items() if k in names}
        model = replace(cfg.model, **over)
        model.validate(path)
        data = cfg.data
        if "anchors" in cand:
            data = replace(cfg.data, anchors=cand["anchors"])
            data.validate(path)
        out.append(replace(cfg, model=model, data=data))
    return out


def train_candidates(candidates: list[TrainConfig], out: Path, cfg_dict: dict, overrides: list, fit_kwargs: dict):
    """The rule that picks a log's model among data.model_candidates: each is trained as ``fit`` trains one
    (into out/candidates/<i>/, its epoch chosen by the validation rule), and the one with the lowest closed-loop
    cost on the validation part (its selected epoch's ``history["select"]``: the record's loop re-run over the
    validation windows, part of the training span, never the held-out span) is the run's result; its checkpoint
    is copied to out/checkpoint.pt. Returns (its config, its FitResult, the record of the choice), or None if
    every candidate diverged."""
    import shutil

    runs, scores = [], []
    for i, (c, over) in enumerate(zip(candidates, overrides)):
        d = out / "candidates" / str(i)
        d.mkdir(parents=True, exist_ok=True)
        print(f"candidate {i} of data.model_candidates: {dict(over) or '(the model config)'}")
        t0 = time.time()
        r = fit(c, d, {**cfg_dict, "model": {**cfg_dict.get("model", {}), **asdict(c.model)}}, None, **fit_kwargs)
        score = min(r.history.get("select") or [math.inf]) if r.stop_reason != "diverged" else math.inf
        runs.append((c, r, time.time() - t0))
        scores.append(score if math.isfinite(score) else math.inf)
    if all(math.isinf(x) for x in scores):
        return None
    pick = min(range(len(scores)), key=scores.__getitem__)
    shutil.copy2(out / "candidates" / str(pick) / CHECKPOINT, out / CHECKPOINT)
    record = {"rule": "lowest closed-loop validation cost (at each candidate's selected epoch)", "chosen": pick,
              "candidates": [{"model": dict(over), "validation_closed_loop_cost": s,
                              "selected_epoch": r.history.get("selected_epoch"), "epochs": r.epochs,
                              "wall_time_s": w} for over, s, (_, r, w) in zip(overrides, scores, runs)]}
    print("model by the validation rule: candidate " + str(pick) + " (closed-loop validation costs "
          + ", ".join(f"{s:.4g}" for s in scores) + " (mm/s)^2)")
    return runs[pick][0], runs[pick][1], record


FOLD_RULE = ("blocked cross-validation over {k} contiguous folds of the training span: each setting is trained on "
             "the other folds' windows and scored by the record's closed loop re-run over the fold's windows, each "
             "window by the log of its cost over its cost at epoch 0 (the identified analytic LuGre); the score is "
             "the mean over every fold's validation windows; the folds train in lockstep and stop together {patience} epochs after that "
             "score's best epoch; the simpler setting is kept unless another is lower by more than the 95 % "
             "t-interval of the paired per-window difference (selection.simplest_unbeaten): the epoch, the fewest that no "
             "other epoch beats so; the candidate, the first listed (the simplest first) that no other candidate beats "
             "so; "
             "the chosen candidate is then retrained on the whole training span for its chosen epochs")


def window_log_ratios(per_window: list[list[float]]) -> list[list[float]]:
    """A fold's window scores: per_window[e][j] is window j's closed-loop validation cost after e epochs (epoch 0:
    the identified analytic LuGre); the score is ln(cost[e][j] / cost[0][j]), the window's log gain over that
    prior (0 at epoch 0, negative: better; +inf for a non-finite or non-positive cost). Each window is its own
    scale: the windows' levels differ 10x on DATA_EMPS (0.17 to 1.46 of their fold's mean), and a difference of
    costs paired over them is then as heavy-tailed as the levels, so one expensive window sets the t-interval;
    the log ratio is scale-free and pairs the gains."""
    base = per_window[0] if per_window else []
    return [[math.log(x / b) if (b > 0 and math.isfinite(b) and x > 0 and math.isfinite(x)) else math.inf
             for x, b in zip(w, base)] for w in per_window]


def choose_epoch(curves: list[list[float]], windows: list[list[list[float]]] | None = None) -> tuple[int, list[dict]]:
    """The epoch rule over folds: curves[f][e] is fold f's closed-loop validation cost after e epochs (0: the
    identified analytic model). Over the epochs every fold reached, the score of e is the mean over the folds (with
    ``windows``: over every fold's validation windows; windows[f][e] are fold f's window scores after e epochs,
    ``window_log_ratios`` in ``train_candidates_folds``); the chosen epoch is the fewest e that no other epoch beats
    by more than the 95 % interval of the paired difference (``selection.simplest_unbeaten``, epochs listed fewest first),
    per fold or per window: the windows resolve a difference that three folds cannot. Every epoch, not only the
    best-scoring one: the best's interval is the widest (its windows spread most), so it alone would keep an
    early epoch that a middle one beats beyond doubt. Returns (e, the rows, each with its interval against e)."""
    from .selection import simplest_unbeaten

    n = min(len(c) for c in curves)
    rows = []
    for e in range(n):
        per = [float(c[e]) for c in curves]
        paired = per if windows is None else [float(x) for w in windows for x in w[e]]
        rows.append({"epoch": e, "score": float(np.mean(paired)), "score_phases": paired, "fold_scores": per})
    return simplest_unbeaten(rows), rows


def train_folds(c: TrainConfig, folds: list, fit_of, label: str = "folds") -> list[tuple[FitResult, list]]:
    """Train candidate c on every fold in lockstep, one epoch of each fold at a time (``fit_epochs``), and
    stop them together: select_patience epochs after the best epoch of the fold rule's score (``choose_epoch``'s:
    the mean over every fold's validation windows of ``window_log_ratios``),
    or when one fold's own rule ends it (region.max_epochs, the plateau, divergence). A fold's own validation
    patience is off: the folds' mean decides, so every fold reaches the same epochs (a fold whose own score
    turned earlier would otherwise cut the range the epoch rule compares). Returns per fold (its FitResult, its
    window costs at each epoch from 0, as ``select`` scored them)."""
    from tqdm import tqdm

    from ..learning.fit import finish, fit_epochs

    c_fold = replace(c, select_patience=0)
    runs, per_windows = [], []
    for fold in folds:
        kwargs, per_window = fit_of(c_fold, fold)
        runs.append(fit_epochs(c_fold, None, None, None, progress=False, **kwargs))
        per_windows.append(per_window)
    results: list = [None] * len(runs)
    best, best_epoch, scored = math.inf, 0, 0
    bar = tqdm(total=c.region.max_epochs, desc=label, unit="epoch")
    while all(r is None for r in results):
        for k, run in enumerate(runs):
            try:
                next(run)
            except StopIteration as done:
                results[k] = done.value
        n = min(len(w) for w in per_windows)  # epochs 0 .. n - 1 are scored on every fold
        for e in range(scored, n):
            score = float(np.mean([x for w in per_windows for x in window_log_ratios([w[0], w[e]])[1]]))
            if math.isfinite(score) and score < best:
                best, best_epoch = score, e
        scored = n
        bar.update(n - 1 - bar.n)
        bar.set_postfix(score=f"{best:.4g}", best_epoch=best_epoch, refresh=False)
        if c.select_patience and n - 1 - best_epoch >= c.select_patience:
            break
    bar.close()
    for k, run in enumerate(runs):
        if results[k] is None:
            results[k] = finish(run, "validation")
    return list(zip(results, per_windows))


def train_candidates_folds(candidates: list[TrainConfig], out: Path, cfg_dict: dict, overrides: list, fold_sets,
                           fit_of, retrain_of):
    """data.folds: the fold rule (FOLD_RULE) picks the candidate and its epoch; the pick is retrained on the whole
    training span and its checkpoint is written to out/checkpoint.pt.

    fold_sets(c): the folds of candidate c (log_training.make_folds); fit_of(c, fold): the keyword arguments of
    its fold's ``fit`` (records, select, closed_loop); retrain_of(c, epochs): those of the retrain. Returns
    (its config, its FitResult, the record of the choice) or None if every candidate diverged on some fold."""
    from .selection import choose, simplest_unbeaten

    rows = []
    for i, (c, over) in enumerate(zip(candidates, overrides)):
        print(f"candidate {i} of data.model_candidates: {dict(over) or '(the model config)'}")
        t0 = time.time()
        curves, raws, epochs, diverged, windows = [], [], [], False, []
        folds = fold_sets(c)
        for fold, (r, per_window) in zip(folds, train_folds(c, folds, fit_of, f"folds of candidate {i}")):
            diverged |= r.stop_reason == "diverged"
            raw = [float(x) for x in r.history.get("select") or [math.inf]]
            raws.append(raw)
            # each fold's costs relative to its epoch 0 (the identified analytic model, the same for every
            # candidate): the folds' levels differ (EMPS: 3x), their relative gains much less
            curves.append([x / raw[0] if raw[0] > 0 else math.inf for x in raw])
            # its windows' log gains over their own epoch-0 cost, epoch by epoch as ``select`` scored them: what
            # the rule's score averages and its intervals pair
            windows.append(window_log_ratios(per_window[:len(raw)]))
            epochs.append(r.epochs)
            print(f"  {fold.label}: validation cost {raw[0]:.4g} (mm/s)^2 at epoch 0, best {min(raw):.4g} at epoch "
                  f"{int(np.argmin(raw))} of {r.epochs} ({r.stop_reason})")
        e, epoch_rows = choose_epoch(curves, windows) if not diverged else (0, [])
        row = epoch_rows[e] if epoch_rows else {"score_phases": [math.inf] * len(curves)}
        rows.append({"candidate": i, "model": dict(over), "selected_epoch": e,
                     "score": row["score"] if epoch_rows else math.inf, "score_phases": row["score_phases"],
                     "fold_scores": row.get("fold_scores", [math.inf] * len(curves)),
                     "fold_epochs": epochs, "fold_curves": raws,
                     "fold_costs": [raw[e] if e < len(raw) else math.inf for raw in raws],
                     "epoch_rule": [{k: r_[k] for k in ("epoch", "score", "diff_vs_reference", "diff_ci95",
                                                          "significant")} for r_ in epoch_rows],
                     "wall_time_s": time.time() - t0})
        print(f"  candidate {i}: epoch {e} by the fold rule, mean window score {rows[-1]['score']:.4g} "
              f"(ln of cost / epoch 0's; a geometric mean ratio of {math.exp(rows[-1]['score']):.4g})")
    if all(not math.isfinite(r["score"]) for r in rows):
        return None
    pick = rows[simplest_unbeaten(rows)]
    choose(rows, 0)  # the record's differences are against the first listed (the reference)
    i = pick["candidate"]
    c = candidates[i]
    epochs = pick["selected_epoch"]
    print(f"model by the fold rule: candidate {i} (mean window scores "
          + ", ".join(f"{r['score']:.4g}" for r in rows) + f", ln of cost / epoch 0's), retrained on the whole training span for "
          f"{epochs} epochs")
    t0 = time.time()
    d = out / "candidates" / str(i)
    d.mkdir(parents=True, exist_ok=True)
    n = max(epochs, 1)  # exactly the chosen epochs: neither the plateau nor the threshold stops the retrain earlier
    c_re = replace(c, region=replace(c.region, max_epochs=n, min_epochs=n))
    result = fit(c_re, d, {**cfg_dict, "model": {**cfg_dict.get("model", {}), **asdict(c.model)},
                           "region": {**cfg_dict.get("region", {}), "max_epochs": c_re.region.max_epochs},
                           "data": {**cfg_dict.get("data", {}), "anchors": c.data.anchors}},
                 None, **retrain_of(c_re, epochs))
    import shutil

    shutil.copy2(d / CHECKPOINT, out / CHECKPOINT)
    folds = len(pick["fold_scores"])
    record = {"rule": FOLD_RULE.format(k=folds, patience=c.select_patience), "chosen": i, "folds": folds,
              "retrain": {"epochs": epochs, "wall_time_s": time.time() - t0, "stop_reason": result.stop_reason},
              "candidates": [{k: r[k] for k in ("model", "selected_epoch", "score", "score_phases", "fold_scores",
                                                 "diff_vs_reference", "diff_ci95", "significant", "fold_epochs",
                                                 "epoch_rule", "fold_costs", "fold_curves", "wall_time_s")}
                             for r in rows],
              "units": "fold_scores (per fold: its closed-loop validation cost over its epoch-0 cost, the "
                       "identified analytic LuGre's), mean_fold_score (their mean), dimensionless; window_scores "
                       "(per validation window of every fold, what the intervals pair: ln of the window's cost over "
                       "its epoch-0 cost), mean_window_score (their mean: the rule's score), diff_* (paired "
                       "differences of window_scores against the first candidate), in ln units; fold_costs, "
                       "fold_curves (each epoch): the costs, (mm/s)^2"}
    for r in record["candidates"]:
        r["window_scores"] = r.pop("score_phases")
        r["mean_window_score"] = r.pop("score")
        r["mean_fold_score"] = float(np.mean(r["fold_scores"]))
    return c, result, record


def main(cfg: TrainConfig, out: Path, raw_cfg=None) -> int:
    """Train, then write metrics.json and the figures; 3 if the cost became non-finite."""
    return run(cfg, out, raw_cfg)[0]


def run(cfg: TrainConfig, out: Path, raw_cfg=None, **fit_extra) -> tuple[int, "FitResult | None"]:
    """``main``, returning (exit code, the FitResult or None); ``fit_extra`` goes to ``fit`` (records, snapshot,
    initial: what reproduce.py's selection and rounds pass)."""
    t_start = time.time()
    slurm = os.environ.get("SLURM_CPUS_PER_TASK", "")
    threads = cfg.threads or (int(slurm) if slurm.isdigit() else 0)  # null in a SLURM job: its cpus_per_task
    if threads:
        torch.set_num_threads(threads)
    cfg_dict = OmegaConf.to_container(raw_cfg, resolve=True) if raw_cfg is not None else asdict(cfg)
    tb: dict = {}  # the SummaryWriter, made at the first epoch: bad input leaves no tb/ behind

    def writer(first_epoch: int | None = None):
        if "w" not in tb:
            from torch.utils.tensorboard import SummaryWriter

            tb["w"] = SummaryWriter(str(out / "tb"), purge_step=first_epoch if cfg.resume else None)
        return tb["w"]

    def log(epoch: int, values: dict) -> None:
        for key, val in values.items():
            writer(epoch).add_scalar(f"train/{key}", val, epoch)

    plan = _plan_log(cfg) if cfg.data.is_file else None
    cfg = plan.cfg if plan is not None else cfg
    prep, plant_choice = (plan.prep, plan.plant_choice) if plan is not None else (None, None)
    model_selection = None
    try:
        if plan is not None and (plan.use_folds or plan.candidates):
            if plan.use_folds:
                picked = train_candidates_folds([c for c, _ in plan.candidates], out, cfg_dict,
                                                cfg.data.model_candidates or [{}], plan.fold_sets, *_fold_fits(plan))
                failed = "training diverged on a fold for every one of data.model_candidates"
            else:
                picked = train_candidates([c for c, _ in plan.candidates], out, cfg_dict, cfg.data.model_candidates,
                                          plan.fit_kwargs)
                failed = f"training diverged for every one of data.model_candidates (their runs: {out / 'candidates'})"
            if picked is None:
                print(f"error: {failed}", flush=True)
                return 3, None
            cfg, result, model_selection = picked
            plant_choice = plan.candidates[model_selection["chosen"]][1]
        else:
            result = fit(cfg, out, cfg_dict, log if cfg.tensorboard else None,
                         **{**(plan.fit_kwargs if plan is not None else {}), **fit_extra})
        if result.stop_reason == "diverged":
            h = result.history
            print(f"error: training diverged at epoch {h['diverged_epoch']}: the cost is {h['diverged_cost']}; the "
                  f"last finite checkpoint (epoch {result.epochs}) is kept in {out / CHECKPOINT}", flush=True)
            return 3, None
        validation_loop_cost = _figures(cfg, result, prep, out, writer if cfg.tensorboard else None)
    finally:
        if "w" in tb:
            tb["w"].close()
    metrics = _metrics(cfg, result, prep, plant_choice, model_selection, validation_loop_cost,
                       result.earlier_s + time.time() - t_start)
    write_text(out / "metrics.json", json.dumps(metrics, indent=2))
    second = "validation" if prep is not None else "held-out"  # a log's second set is its training span's validation part
    print(f"region {cfg.region.name}: E = {metrics['cost']:.4g} (mm/s)^2, {second} {metrics['heldout_cost']:.4g}, "
          f"{result.epochs} epochs, converged={result.converged} ({result.stop_reason}), "
          f"{metrics['wall_time_s']:.0f} s -> {out}")
    return 0, result


SIGMA0_RULE = ("the nominal sigma0 (Fc / 10 um) unless the identified sigma0's analytic LuGre scores lower beyond the "
               "95 % t-interval of the per-window difference of ln(closed-loop validation cost), over {where}")


class _PlantRules:
    """The nominal plant's J, B and then the prior's sigma0 of a log's training, chosen on validation once per set
    of the model fields the identified analytic LuGre depends on (the nets start at zero correction): ``single``
    by the validation part (log_training.select_plant), ``by_folds`` by the folds; each returns (the config with
    its choices, the record: the plant rule's, with the sigma0 rule's under "sigma0")."""

    def __init__(self, prep):
        self.prep, self.plants, self.folds, self.sigma0s = prep, {}, {}, {}

    def _sigma0(self, c: TrainConfig, record: dict | None, parts, where: str) -> tuple[TrainConfig, dict | None]:
        """model.identify_sigma0 on a log: the nominal sigma0 (the simpler: one parameter fewer) unless the
        identified one is better beyond the interval, each window's score ln(its cost). Why a rule: a record
        sampled at 1 kHz with 50 nm counts may not resolve the pre-sliding range, and then sigma0 is not
        identifiable (EMPS: 1e4 to 4e8 N/m from fold to fold) while it sets the friction's step at reversals."""
        from ..learning import log_training
        from .selection import choose

        if not (c.model.init == "identified" and c.model.identify_sigma0):
            return c, record
        m = c.model
        key = (where, m.residual, m.input_lead, m.learn_sigma1, m.identify_plant, m.identify_ripple,
               tuple(m.ripple_features), c.data.anchors)
        if key not in self.sigma0s:
            costs, reports = log_training.prior_window_costs(c, [{"identify_sigma0": False}, {"identify_sigma0": True}],
                                                             parts, self.prep)
            ln = [[math.log(x) if x > 0 and math.isfinite(x) else math.inf for part in v for x in part]
                  for v in costs]
            rows = [{"score": float(np.mean(v)), "score_phases": v, "flag": f} for v, f in zip(ln, (False, True))]
            flag = choose(rows, 0)["flag"]
            self.sigma0s[key] = flag, {
                "rule": SIGMA0_RULE.format(where=where), "identify_sigma0": flag,
                "sigma0_nominal": float(self.prep.nominal.friction.sigma0),
                "sigma0_identified": [float(r.get("identified", {}).get("sigma0", math.nan)) for r in reports[1]],
                "window_costs_nominal_sigma0": costs[0], "window_costs_identified_sigma0": costs[1],
                "diff_vs_reference": rows[1]["diff_vs_reference"], "diff_ci95": rows[1]["diff_ci95"]}
            print(f"sigma0 by the validation rule ({where}): {'identified' if flag else 'nominal'} (identified minus "
                  f"nominal, mean ln window cost {rows[1]['diff_vs_reference']:+.3g} +- {rows[1]['diff_ci95']:.3g})")
        flag, choice = self.sigma0s[key]
        return replace(c, model=replace(c.model, identify_sigma0=flag)), {**(record or {}), "sigma0": choice}

    def fold_sets(self, c: TrainConfig):
        """The folds of data.anchors (their training records carry the anchors), made once."""
        from ..learning import log_training

        if c.data.anchors not in self.folds:
            self.folds[c.data.anchors] = log_training.make_folds(self.prep, c.data, c.region.name)
        return self.folds[c.data.anchors]

    def single(self, c: TrainConfig) -> tuple[TrainConfig, dict | None]:
        c, record = self._plant_single(c)
        return self._sigma0(c, record, [(self.prep.train, self.prep.validation_windows)], "the validation part")

    def by_folds(self, c: TrainConfig) -> tuple[TrainConfig, dict | None]:
        c, record = self._plant_by_folds(c)
        return self._sigma0(c, record, [(f.train, f.validation_windows) for f in self.fold_sets(c)],
                            "every fold's validation windows")

    def _plant_single(self, c: TrainConfig) -> tuple[TrainConfig, dict | None]:
        from ..learning import log_training

        if not (c.model.init == "identified" and c.model.identify_plant):  # false: the least-squares J, B
            return c, None
        key = (c.model.init, c.model.residual, c.model.input_lead, c.model.learn_sigma1)
        if key not in self.plants:
            self.plants[key] = log_training.select_plant(c, self.prep)
            flag, choice = self.plants[key]
            print(f"nominal plant by the validation rule: {'re-identified' if flag else 'least-squares'} J, B "
                  f"(closed-loop validation cost {choice['validation_cost_reidentified_plant']:.4g} vs "
                  f"{choice['validation_cost_least_squares_plant']:.4g} (mm/s)^2)")
        flag, choice = self.plants[key]
        return replace(c, model=replace(c.model, identify_plant=flag)), choice

    def _plant_by_folds(self, c: TrainConfig) -> tuple[TrainConfig, dict | None]:
        """With data.folds: the least-squares J, B (the simpler) unless the re-identified plant's mean fold cost is
        lower by more than the paired interval (selection.choose)."""
        from ..learning import log_training
        from .selection import choose

        if not (c.model.init == "identified" and c.model.identify_plant):
            return c, None
        key = (c.model.init, c.model.residual, c.model.input_lead, c.model.learn_sigma1, c.data.anchors)
        if key not in self.plants:
            costs = log_training.fold_plant_costs(c, self.fold_sets(c), self.prep)
            rows = [{"score": float(np.mean(costs[f])), "score_phases": costs[f], "flag": f} for f in (False, True)]
            flag = choose(rows, 0)["flag"]
            self.plants[key] = flag, {"rule": "the least-squares J, B unless the re-identified plant's identified "
                                              "analytic LuGre has a lower mean fold cost beyond the paired interval",
                                      "fold_costs_least_squares_plant": costs[False],
                                      "fold_costs_reidentified_plant": costs[True],
                                      "diff_ci95": rows[1]["diff_ci95"], "identify_plant": flag}
            print(f"nominal plant by the fold rule: {'re-identified' if flag else 'least-squares'} J, B (mean "
                  f"fold cost {rows[1]['score']:.4g} vs {rows[0]['score']:.4g} (mm/s)^2, difference "
                  f"{rows[1]['diff_vs_reference']:+.3g} +- {rows[1]['diff_ci95']:.3g})")
        flag, choice = self.plants[key]
        return replace(c, model=replace(c.model, identify_plant=flag)), choice


@dataclass
class _LogPlan:
    """A recorded log's training (``_plan_log``): the run's config after the plant rule, the prepared log, whether
    candidates are chosen by folds, the (candidate, its plant record) pairs, the run's plant record, the
    checkpoint's log info, the validation yardstick, the folds and what ``fit`` takes for the whole span."""

    cfg: TrainConfig
    prep: Any
    use_folds: bool
    candidates: list
    plant_choice: Optional[dict]
    info: dict
    select: Callable
    fold_sets: Callable
    fit_kwargs: dict


def _plan_log(cfg: TrainConfig) -> _LogPlan:
    """Read and prepare the log of ``cfg.data`` (bad config is refused before the file is read) and apply the
    plant rule to the run and to every data.model_candidates candidate."""
    from ..learning import log_training
    from ..learning.closed_loop import closed_loop_cost

    cfg.validate()  # bad config before reading the file
    candidate_configs(cfg)
    require(not (cfg.resume and cfg.data.model_candidates), "resume",
            "false with data.model_candidates (each candidate is a run of its own; data.model_candidates=[] "
            "resumes one)", cfg.resume)
    prep = log_training.prepare(cfg.data, cfg.region.name)
    cfg = log_training.training_config(cfg, prep)
    rules = _PlantRules(prep)
    use_folds = cfg.data.folds >= 2
    candidates: list[tuple[TrainConfig, dict | None]] = []
    if use_folds:
        require(not cfg.resume, "resume", "false with data.folds (a fold run is several runs; data.folds=0 "
                "resumes one)", cfg.resume)
        rule_of = rules.by_folds
        candidates = [rule_of(c) for c in (candidate_configs(cfg) if cfg.data.model_candidates else [cfg])]
    else:
        rule_of = rules.single
        if cfg.data.model_candidates:
            candidates = [rule_of(c) for c in candidate_configs(cfg)]
    plant_choice = None
    if not (use_folds and cfg.data.model_candidates):  # else the run's config is the chosen candidate's
        cfg, plant_choice = rule_of(cfg)
    info = {"offset": prep.reference.offset, "path": prep.log.path, "sha256": prep.log.sha256,
            "dt": prep.log.dt, "train_span_s": [float(prep.log.t[k]) for k in (prep.train_span[0],
                                                                               prep.train_span[1] - 1)]}

    def select(model, nominal):  # the validation yardstick: the record's closed loop on the validation part
        return float(closed_loop_cost(model, prep.record_plant(nominal), prep.validation_windows, compiled=True))

    require(use_folds or not any("anchors" in c for c in cfg.data.model_candidates), "data.model_candidates",
            "without 'anchors' unless data.folds >= 2 (a candidate's anchors change its training records; "
            "data.anchors sets them for every candidate)", list(cfg.data.model_candidates))
    train_records = log_training.with_anchors(prep.train, prep, cfg.data.anchors)
    fit_kwargs = {"records": (train_records, prep.validation), "checkpoint_extra": info, "select": select,
                  "closed_loop": (prep.record_plant, prep.train_windows, prep.validation_windows),
                  **_correction(cfg, prep)}
    print(f"log {prep.log.path}: {prep.train.u.shape[0]} training + {prep.validation.u.shape[0]} validation "
          f"'{cfg.region.name}' windows of {prep.train.u.shape[1] * prep.log.dt:g} s; objective "
          f"{cfg.resolved_objective}")
    return _LogPlan(cfg, prep, use_folds, candidates, plant_choice, info, select, rules.fold_sets, fit_kwargs)


def _correction(c: TrainConfig, prep) -> dict:
    """``fit``'s correction_span and rest_speed for a log (m/s): data.correction_span x the training span's peak
    speed, data.rest_counts x its encoder count per sample (the whole span's for every fold: the folds judge the
    model that is retrained on it; ``fit`` sets them on a residual MBNN only)."""
    return {"correction_span": c.data.correction_span * prep.peak_speed,
            "rest_speed": c.data.rest_counts * prep.encoder_count / prep.log.dt}


def _fold_fits(plan: _LogPlan) -> tuple[Callable, Callable]:
    """(fit_of, retrain_of) of ``train_candidates_folds``: what ``fit`` takes to train on a fold (scored by that
    fold's closed loop), and to retrain on the whole training span up to the chosen epoch."""
    from ..learning import log_training
    from ..learning.closed_loop import closed_loop_window_costs, loop_windows

    prep, info = plan.prep, plan.info

    def fit_of(c: TrainConfig, fold) -> tuple[dict, list]:
        per_window: list[list[float]] = []  # each scoring's window costs, in the order ``fit`` calls select

        def select_fold(model, nominal):
            costs = closed_loop_window_costs(model, prep.record_plant(nominal), fold.validation_windows)
            per_window.append([float(x) for x in costs])
            return float(costs.mean())

        return {"records": (fold.train, fold.validation), "checkpoint_extra": info, "select": select_fold,
                "closed_loop": (prep.record_plant, fold.train_windows, fold.validation_windows),
                **_correction(c, prep)}, per_window

    def retrain_of(c: TrainConfig, epochs: int) -> dict:
        whole, starts = log_training.whole_span(prep, c.data, c.region.name)
        n = whole.u.shape[-1] - int(whole.start[0])
        at = {}

        def mark(epoch, model):
            at["epoch"] = epoch

        def select_epoch(model, nominal):  # the chosen epoch's weights are the result (inf: not chosen)
            return plan.select(model, nominal) if at["epoch"] == epochs else float("inf")

        return {"records": (whole, prep.validation), "checkpoint_extra": info, "select": select_epoch,
                "snapshot": mark, "closed_loop": (prep.record_plant, loop_windows(prep.log, starts, n,
                                                                                  c.data.warmup_s),
                                                  prep.validation_windows),
                **_correction(c, prep)}

    return fit_of, retrain_of


def _figures(cfg: TrainConfig, result: FitResult, prep, out: Path, writer) -> Optional[float]:
    """cost.png, friction_heldout.png (windows.png for a log), TensorBoard's figure and hparams (``writer``: None
    without TensorBoard); returns a log's closed-loop validation cost (the yardstick of both objectives)."""
    from ..learning.closed_loop import closed_loop_cost
    from ..report.plots import plot_cost, plot_friction_estimate
    from ..report.plots_recorded import plot_windows

    history, epochs, nominal, heldout = result.history, result.epochs, result.nominal, result.heldout
    plot_cost(history, cfg.region.threshold, out / "cost.png", f"LuGre MBNN, region '{cfg.region.name}'",
              recorded=prep is not None)
    with torch.no_grad():
        _, f_hat = nominal_response(result.model, nominal, heldout, cfg.method)
    fig = plot_friction_estimate(heldout, f_hat, cfg.plant.dt, out / "friction_heldout.png")
    if writer is not None:
        writer().add_figure("heldout/friction", fig, epochs)
        writer().add_hparams(hparams(cfg), {
            "hparam/cost": history["cost"][-1] if history["cost"] else history.get("initial_cost"),
            "hparam/heldout_cost": history["heldout_cost"][-1] if history["heldout_cost"] else float("nan"),
            "hparam/epochs": epochs, "hparam/converged": float(result.converged)}, run_name="hparams")
    if prep is None:
        return None
    plot_windows(prep, cfg.region.name, out / "windows.png")
    with torch.no_grad():  # the common yardstick of both objectives (docs/recorded-data.md)
        return float(closed_loop_cost(result.model.cpu(), prep.record_plant(nominal), prep.validation_windows,
                                     compiled=True))


def _metrics(cfg: TrainConfig, result: FitResult, prep, plant_choice, model_selection, validation_loop_cost,
             wall_time_s: float) -> dict:
    """metrics.json: costs in (mm/s)^2, the stop, the model, the nominal plant and, for a log, its record."""
    history, init_report, nominal = result.history, result.init_report, result.nominal
    return {
        "region": cfg.region.name,
        "cost": history["cost"][-1] if history["cost"] else history.get("initial_cost"),
        "heldout_cost": history["heldout_cost"][-1] if history["heldout_cost"] else None,
        "initial_cost": history.get("initial_cost"),
        "threshold": cfg.region.threshold,
        "epochs": result.epochs,
        "converged": result.converged,
        "stop_reason": result.stop_reason,
        "wall_time_s": wall_time_s,  # summed over resumes
        "torch_threads": torch.get_num_threads(),  # intra-op threads it ran with (threads, or torch's default)
        "optimizer": cfg.optim.name,
        "init": cfg.model.init,
        "residual": cfg.model.residual,
        "inputs": list(cfg.model.inputs),  # model.inputs beyond the velocity ([]: the paper's)
        "net_inputs": [n for n in cfg.model.net_inputs if n in cfg.model.inputs],  # those the coefficient nets read
        "nominal_sensor": cfg.region.nominal_sensor,
        # the cost if the learner knew the simulated plant exactly (objective.floor_cost)
        "floor_cost": None if prep else floor_cost(cfg.plant.simulated_stage, result.train.to("cpu"), cfg.plant.dt),
        "nominal_plant": {"J": nominal.J, "B": nominal.B},  # what the cost ran through (kg, N s/m)
        **({"identified_lugre": init_report["identified"],
            "cost_identified_analytic": init_report["cost_identified_params"]} if init_report else {}),
        # model.identify_ripple: the ripple's amplitudes a_l (N / Fc nominal) identified with the LuGre prior
        **({"identified_ripple": init_report["identified_ripple"]} if "identified_ripple" in (init_report or {})
           else {}),
        "hidden": list(cfg.model.sizes()),
        "data": cfg.data.name,
        "objective": cfg.resolved_objective,
        **({"log": {"path": prep.log.path, "sha256": prep.log.sha256, "J": nominal.J, "B": nominal.B,
                    "offset": prep.reference.offset, "dt": prep.log.dt,
                    "coulomb_viscous_train": vars(prep.reference), "plant_selection": plant_choice,
                    "validation_closed_loop_cost": validation_loop_cost, "model_selection": model_selection,
                    "selected_epoch": history.get("selected_epoch"),
                    "windows": {"train": prep.train.labels, "validation": prep.validation.labels}}} if prep else {}),
        "units": "cost, heldout_cost, initial_cost, floor_cost, threshold: (mm/s)^2, eq 25 averaged over the window",
    }
