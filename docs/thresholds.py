"""The measurements of docs/thresholds.md (run from the repository root, one thread is enough):

    python docs/thresholds.py curves OUT.png RUN_DIR [RUN_DIR ...]   # learning curves + table of train.py runs
    python docs/thresholds.py start_phases [K]                       # the default start region's phase-mean cost
    python docs/thresholds.py reverse_prior_phases K [method=fixed substeps=20]  # region=reverse's initial cost
    python docs/thresholds.py reverse_length_round RUN_DIR D[,D...] OUT  # docs/results.md: a reversal round per length
    python docs/thresholds.py literal_init_fit [JOINT_ITERS]          # how closely plain nets hold a LuGre at init
    python docs/thresholds.py reverse_true_lugre [K]                  # region=reverse: the plant's own LuGre's cost
    python docs/thresholds.py reverse_phases K A_DIR [A_DIR ...] -- B_DIR [B_DIR ...]  # two sets of reversal runs
    python docs/thresholds.py reverse_spread_phases SEED P OUT_DIR   # train.py region=reverse, records at P phases
    python docs/thresholds.py round_records RUN_DIR [EPOCHS]  # docs/results.md: a realistic run's start nets

``curves`` reads each run directory's checkpoint.pt history and metrics.json and writes OUT.png (cost per epoch,
the initial cost at epoch 0, the region's threshold dashed) and prints a Markdown table (per run: seed, initial
cost, final cost, epochs, stop reason, held-out cost).

``start_phases`` trains the default start network as ``python scripts/train.py region=start`` does (records at
encoder phase 0), then scores its prior (the re-identified LuGre, i.e. the network before its first epoch) and
the trained network on the same 16 training and 4 held-out commands recorded at K stratified encoder phases
(``sensors.position_offset`` = (i + u_i) / K counts, phase.seed 0): the phase mean of eq 25's cost with the
95 % t-interval, and the paired difference trained - prior with its interval.

``reverse_phases`` scores the trained reversal networks of two sets of train.py runs (A and B, the same seeds in
the same order, e.g. two model configurations) on region=reverse's 16 training and 4 held-out commands recorded at
K stratified encoder phases: each run's phase mean of eq 25's cost, each set's mean over its runs with the 95 %
t-interval over the runs, and the paired difference B - A (run by run, each the phase mean) with its interval.

``reverse_spread_phases`` trains train.py's reversal network (region=reverse, seed SEED) on the same 16 training
commands, command i recorded at encoder phase (i mod P) / P counts instead of all at phase 0 (the held-out commands
at phase 0, as train.py), and writes OUT_DIR/checkpoint.pt for ``reverse_phases``.

``reverse_true_lugre`` scores the plant's own LuGre (true parameters, J and B) in eq 25 on region=reverse's records
at K phases, beside the re-identified prior (its function's docstring has the details).

``reverse_length_round`` (docs/results.md) gives the chosen reversal network of a ``reproduce.py plant=realistic``
run one eq 25 round on reversal records of each length D, recorded with the chosen pair in the loop, and scores
each snapshot with the chosen start network on reproduce's validation set.

``round_records`` (for docs/results.md's ``plant=realistic`` section) reads a ``python scripts/reproduce.py
plant=realistic`` run directory: its inputs variant's start network before the round (inputs_train_start) and
after round 1's training (inputs_round_1/train_start). It records region=start's 16 training commands on the
realistic plant without compensation and with the pre-round pair (inputs_train_start, inputs_train_reverse) in the
loop through the state blend at BlendConfig's defaults, and prints each network's eq 25 cost on each record set,
with the residual v_n - v_meas (RMS, mm/s), the estimate minus the records' true friction (mean, N; that friction
leaves out the motor's ripple, which the nets learn with it) and the mean speed over
time windows. The compensated records' cost of the pre-round network is printed beside the run's own
(inputs_round_1/train_start/metrics.json initial_cost): equal when the records are the round's. With EPOCHS, the
pre-round network is also trained EPOCHS epochs (Levenberg-Marquardt, as the round; no plateau stop) on the
compensated records alone and on both sets together (their held-out commands recorded the same way), and a network
of its configuration is trained as long on both sets from the init train.py gives it (identified on those
records); each result's eq 25 cost on each set's training and held-out commands is printed.
"""
from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

import torch


def curves(out: str, runs: list[str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    rows = []
    threshold = None
    for d in map(Path, runs):
        ck = torch.load(d / "checkpoint.pt", weights_only=True)
        h = ck["history"]
        if (d / "metrics.json").exists():
            m = json.loads((d / "metrics.json").read_text())
        else:  # a run still going: its last checkpoint
            m = {"threshold": ck["config"]["region"]["threshold"], "initial_cost": h["initial_cost"],
                 "cost": h["cost"][-1], "epochs": len(h["cost"]), "stop_reason": "(running)",
                 "heldout_cost": h["heldout_cost"][-1]}
        seed = ck["config"].get("seed")
        inputs = ck["config"].get("model", {}).get("inputs") or []
        seed = f"{seed}" + (f" inputs={list(inputs)}" if inputs else "")
        y = [h["initial_cost"]] + list(h["cost"])
        ax.semilogy(range(len(y)), y, marker=".", ms=3, label=f"seed {seed}")
        threshold = m["threshold"]
        rows.append((seed, m["initial_cost"], m["cost"], m["epochs"], m["stop_reason"], m["heldout_cost"]))
    ax.axhline(threshold, ls="--", c="k", lw=1, label=f"threshold {threshold:g}")
    ax.set_xlabel("epoch")
    ax.set_ylabel("E, eq 25 (mm/s)$^2$")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print("| seed | initial cost | final cost | epochs | stop | held-out cost |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]:.5f} | {r[2]:.5f} | {r[3]} | {r[4]} | {r[5]:.5f} |")


def start_phases(k: int) -> None:
    from lugre_torch.experiments.compensate import PhaseConfig
    from lugre_torch.learning.fit import TrainConfig, build_model, fit, training_plant
    from lugre_torch.learning.objective import cost
    from lugre_torch.learning.records import record
    from lugre_torch.physics.metrics import mean_ci95, paired

    torch.set_num_threads(1)
    cfg = TrainConfig(tensorboard=False)  # region=start, the defaults of scripts/train.py
    loop = cfg.plant.loop(cfg.sensors, cfg.controller)
    train, heldout = record(loop, cfg.region), record(loop, cfg.region, heldout=True)
    prior, report = build_model(cfg, train)
    result = fit(cfg, records=(train, heldout), progress=False)
    nominal = training_plant(cfg, report)
    print(f"train.py region=start: initial {result.history['initial_cost']:.5f}, final "
          f"{result.history['cost'][-1]:.5f} (mm/s)^2, {result.epochs} epochs ({result.stop_reason}); "
          f"threshold {cfg.region.threshold}")
    out = {"prior": {"train": [], "heldout": []}, "trained": {"train": [], "heldout": []}}
    for frac in PhaseConfig(count=k).fractions():
        sensors = replace(cfg.sensors, position_offset=float(frac) * cfg.sensors.blu)
        lp = cfg.plant.loop(sensors, cfg.controller)
        recs = {"train": record(lp, cfg.region), "heldout": record(lp, cfg.region, heldout=True)}
        with torch.no_grad():
            for name, model in (("prior", prior), ("trained", result.model)):
                for part, rec in recs.items():
                    out[name][part].append(float(cost(model, nominal, rec)))
    print(f"\n{k} encoder phases, eq 25's cost (mm/s)^2, mean +- 95 % half-width:\n")
    print("| commands | prior (identified LuGre, before training) | trained | trained - prior (paired) |")
    print("|---|---|---|---|")
    for part in ("train", "heldout"):
        a, b = out["prior"][part], out["trained"][part]
        (ma, ha), (mb, hb), (md, hd) = mean_ci95(a), mean_ci95(b), paired(b, a)
        print(f"| {part} ({len(a)} phases) | {ma:.5f} +- {ha:.5f} | {mb:.5f} +- {hb:.5f} | {md:+.5f} +- {hd:.5f} |")
    print("\nper phase:", json.dumps(out))


def reverse_prior_phases(k: int, overrides: list[str]) -> None:
    """region=reverse's initial cost (the re-identified LuGre prior, before any epoch) at K encoder phases: each
    phase's own records, identification and cost, as train.py would start at that phase. overrides: plant
    integrator settings, e.g. method=fixed substeps=20 (the integration before plant.integrator)."""
    from lugre_torch.experiments.compensate import PhaseConfig
    from lugre_torch.learning.fit import TrainConfig, build_model, training_plant
    from lugre_torch.learning.objective import cost
    from lugre_torch.learning.records import RegionConfig, record
    from lugre_torch.physics.metrics import mean_ci95

    torch.set_num_threads(1)
    cfg = TrainConfig(region=RegionConfig.preset("reverse"), tensorboard=False)
    integ = cfg.plant.integrator
    for o in overrides:
        key, val = o.split("=")
        integ = replace(integ, **{key: type(getattr(integ, key))(val)})
    cfg = replace(cfg, plant=replace(cfg.plant, integrator=integ))
    vals = []
    for frac in PhaseConfig(count=k).fractions() if k > 1 else [0.0]:
        sensors = replace(cfg.sensors, position_offset=float(frac) * cfg.sensors.blu)
        c = replace(cfg, sensors=sensors)
        train = record(c.plant.loop(sensors, c.controller), c.region)
        model, report = build_model(c, train)
        with torch.no_grad():
            vals.append(float(cost(model, training_plant(c, report), train)))
        print(f"phase {frac:.4f} counts: initial cost {vals[-1]:.5f}", flush=True)
    m, h = mean_ci95(vals)
    print(f"{integ}: initial cost over {k} phases {m:.5f} +- {h:.5f} (min {min(vals):.5f}, max {max(vals):.5f})")


def reverse_true_lugre(k: int) -> None:
    """region=reverse's records at K encoder phases: eq 25's cost of the plant's own LuGre (its true parameters and
    J, B; the analytic coefficient functions, eqs 13-17, read on v_meas advanced by the model's input lead and by
    none) beside the re-identified prior's, each phase's own records and identification, as train.py at that
    phase. The true model is what a learner of the right family, with nothing left to identify, would score. At the
    first phase it also prints the true LuGre's cost with its sigma1 scaled, and the identified parameters."""
    from lugre_torch.experiments.compensate import PhaseConfig
    from lugre_torch.learning.fit import TrainConfig, build_model, training_plant
    from lugre_torch.learning.mbnn import lead_velocity, previous
    from lugre_torch.learning.objective import _coefficient_residuals, cost
    from lugre_torch.learning.records import RegionConfig, record
    from lugre_torch.physics.friction import bilinear_coefficients
    from lugre_torch.physics.metrics import mean_ci95, paired

    torch.set_num_threads(1)
    cfg = TrainConfig(region=RegionConfig.preset("reverse"), tensorboard=False)
    true, T = cfg.plant.simulated_stage, cfg.plant.dt
    names = ("prior", "true LuGre, lead 0", f"true LuGre, lead {cfg.model.input_lead:g}")
    out = {name: {"train": [], "heldout": []} for name in names}
    for frac in PhaseConfig(count=k).fractions() if k > 1 else [0.0]:
        sensors = replace(cfg.sensors, position_offset=float(frac) * cfg.sensors.blu)
        c = replace(cfg, sensors=sensors)
        lp = c.plant.loop(sensors, c.controller)
        recs = {"train": record(lp, c.region), "heldout": record(lp, c.region, heldout=True)}
        model, report = build_model(c, recs["train"])
        nominal = training_plant(c, report)
        with torch.no_grad():
            for part, rec in recs.items():
                out["prior"][part].append(float(cost(model, nominal, rec)))
                for name, lead in zip(names[1:], (0.0, cfg.model.input_lead)):
                    v = lead_velocity(rec.v_meas, lead)
                    coeffs = bilinear_coefficients(v, previous(v), T, true.friction, c.region.stribeck)
                    r = _coefficient_residuals(true, rec, T, lead)(*coeffs, true.friction.sigma1)
                    out[name][part].append(float(0.5 * r.pow(2).mean()))
        print(f"phase {frac:.4f} counts:", {n: round(out[n]["train"][-1], 5) for n in names}, flush=True)
        if len(out["prior"]["train"]) == 1:  # the first phase: the cost against sigma1 alone
            lead = cfg.model.input_lead
            v = lead_velocity(recs["train"].v_meas, lead)
            scan = {}
            for scale in (0.9, 0.95, 1.0, 1.05, 1.1):
                law = replace(true.friction, sigma1=true.friction.sigma1 * scale)
                coeffs = bilinear_coefficients(v, previous(v), T, law, c.region.stribeck)
                with torch.no_grad():
                    r = _coefficient_residuals(true, recs["train"], T, lead)(*coeffs, law.sigma1)
                scan[scale] = round(float(0.5 * r.pow(2).mean()), 5)
            print(f"  true LuGre, lead {lead:g}, sigma1 x scale (training commands): {scan}; identified: "
                  f"{report['identified']}", flush=True)
    print(f"\n{k} encoder phases, eq 25's cost (mm/s)^2, mean +- 95 % half-width (threshold "
          f"{cfg.region.threshold}):\n")
    print("| commands | " + " | ".join(names) + " | true (lead 0) - prior, paired |")
    print("|---|" + "---|" * (len(names) + 1))
    for part in ("train", "heldout"):
        cells = [f"{m:.5f} +- {h:.5f}" for m, h in (mean_ci95(out[n][part]) for n in names)]
        md, hd = paired(out[names[1]][part], out["prior"][part])
        print(f"| {part} | " + " | ".join(cells) + f" | {md:+.5f} +- {hd:.5f} |")
    print("\nper phase:", json.dumps(out))


def reverse_phases(k: int, a_dirs: list[str], b_dirs: list[str]) -> None:
    from lugre_torch.experiments.compensate import PhaseConfig
    from lugre_torch.learning.checkpoint import load_checkpoint, model_from_checkpoint
    from lugre_torch.learning.fit import TrainConfig
    from lugre_torch.learning.objective import cost
    from lugre_torch.learning.records import RegionConfig, record
    from lugre_torch.physics.metrics import mean_ci95, paired

    torch.set_num_threads(1)
    if len(a_dirs) != len(b_dirs) or not a_dirs:
        raise SystemExit("reverse_phases: A and B need the same number of run directories (>= 1)")
    cfg = TrainConfig(region=RegionConfig.preset("reverse"), tensorboard=False)
    runs = []
    for d in a_dirs + b_dirs:
        ck = load_checkpoint(Path(d) / "checkpoint.pt")
        nominal = replace(cfg.plant.nominal, J=ck["nominal_plant"]["J"], B=ck["nominal_plant"]["B"])
        runs.append((model_from_checkpoint(ck), nominal))
    scores = {part: [[] for _ in runs] for part in ("train", "heldout")}  # [run][phase]
    for frac in PhaseConfig(count=k).fractions():
        sensors = replace(cfg.sensors, position_offset=float(frac) * cfg.sensors.blu)
        lp = cfg.plant.loop(sensors, cfg.controller)
        recs = {"train": record(lp, cfg.region), "heldout": record(lp, cfg.region, heldout=True)}
        with torch.no_grad():
            for part, rec in recs.items():
                for i, (model, nominal) in enumerate(runs):
                    scores[part][i].append(float(cost(model, nominal, rec)))
        print(f"phase {frac:.4f} counts done", flush=True)
    n = len(a_dirs)
    print(f"\n{k} encoder phases, eq 25's cost (mm/s)^2; each run's phase mean, then mean +- 95 % half-width "
          f"over the {n} runs:\n")
    print("| commands | A | B | B - A (paired by run) |")
    print("|---|---|---|---|")
    for part in ("train", "heldout"):
        means = [sum(v) / len(v) for v in scores[part]]
        a, b = means[:n], means[n:]
        (ma, ha), (mb, hb), (md, hd) = mean_ci95(a), mean_ci95(b), paired(b, a)
        print(f"| {part} | {ma:.5f} +- {ha:.5f} | {mb:.5f} +- {hb:.5f} | {md:+.5f} +- {hd:.5f} |")
        print(f"|   per run | {' '.join(f'{x:.5f}' for x in a)} | {' '.join(f'{x:.5f}' for x in b)} | |")
    print("\nper run and phase:", json.dumps(scores))


def reverse_spread_phases(seed: int, p: int, out: str) -> None:
    from lugre_torch.learning.fit import TrainConfig, fit
    from lugre_torch.learning.records import RegionConfig, concat_records, record

    torch.set_num_threads(1)
    cfg = TrainConfig(region=RegionConfig.preset("reverse"), tensorboard=False, seed=seed)
    parts = []
    for j in range(p):
        sensors = replace(cfg.sensors, position_offset=j / p * cfg.sensors.blu)
        rec = record(cfg.plant.loop(sensors, cfg.controller), cfg.region)
        idx = [i for i in range(cfg.region.n_train) if i % p == j]
        parts.append(replace(rec, u=rec.u[idx], v_meas=rec.v_meas[idx], v=rec.v[idx], friction=rec.friction[idx],
                             start=rec.start[idx], labels=[rec.labels[i] for i in idx],
                             x_meas=None if rec.x_meas is None else rec.x_meas[idx]))
    heldout = record(cfg.plant.loop(cfg.sensors, cfg.controller), cfg.region, heldout=True)
    Path(out).mkdir(parents=True, exist_ok=True)
    r = fit(cfg, Path(out), records=(concat_records(*parts), heldout), progress=False)
    h = r.history
    print(f"seed {seed}, records at {p} phases: {h['initial_cost']:.5f} -> {h['cost'][-1]:.5f} (mm/s)^2 in "
          f"{r.epochs} epochs ({r.stop_reason}), held-out {h['heldout_cost'][-1]:.5f}")


def round_records(run: str, epochs: int = 0) -> None:
    import lugre_torch as lt
    from lugre_torch.experiments.baselines import BlendConfig, mbnn_compensator
    from lugre_torch.learning.checkpoint import load_checkpoint, model_from_checkpoint
    from lugre_torch.learning.mbnn import pair_arrays
    from lugre_torch.learning.objective import nominal_response
    from lugre_torch.learning.records import RegionConfig, record

    d = Path(run)
    ck = load_checkpoint(d / "inputs_train_start" / "checkpoint.pt")  # its init report seeds the warm fits below
    before = model_from_checkpoint(ck)
    after = lt.load_model(d / "inputs_round_1" / "train_start" / "checkpoint.pt")
    reverse = lt.load_model(d / "inputs_train_reverse" / "checkpoint.pt")
    plant = lt.PlantConfig.preset("realistic")
    loop = plant.loop(lt.Sensors(), lt.Controller())
    region = RegionConfig.preset("start")
    comp, arrays = mbnn_compensator("mbnn_state", BlendConfig(), plant), pair_arrays(before, reverse)
    sets = {"uncompensated": record(loop, region), "compensated": record(loop, region, compensator=comp, mbnn=arrays)}
    nominal = plant.nominal  # identify_plant false: the nets' nominal plant is the preset's
    edges = [0.0, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0]
    own = json.loads((d / "inputs_round_1" / "train_start" / "metrics.json").read_text())["initial_cost"]
    for rname, rec in sets.items():
        t = torch.arange(rec.u.shape[1], dtype=torch.float64) * plant.dt
        for mname, model in (("before the round", before), ("after round 1", after)):
            with torch.no_grad():
                v_n, friction = nominal_response(model, nominal, rec)
            r, df = (v_n - rec.v_meas) * 1e3, friction - rec.friction
            e = float(0.5 * r.pow(2).mean())
            note = f" (the run's: {own:.4f})" if rname == "compensated" and model is before else ""
            print(f"{rname} records, the start network {mname}: E = {e:.4f} (mm/s)^2{note}")
            print("| window (s) | residual RMS (mm/s) | estimate - true friction, mean (N) | mean speed (mm/s) |")
            print("|---|---|---|---|")
            for a, b in zip(edges[:-1], edges[1:]):
                s = (t >= a) & (t < b)
                print(f"| {a:g}-{b:g} | {float(r[:, s].pow(2).mean().sqrt()):.3f} | {float(df[:, s].mean()):+.2f} | "
                      f"{float(rec.v[:, s].abs().mean() * 1e3):.1f} |")
    if not epochs:
        return
    from types import SimpleNamespace

    from lugre_torch.learning.fit import TrainConfig, fit
    from lugre_torch.learning.objective import cost
    from lugre_torch.learning.optim import OptimConfig
    from lugre_torch.learning.records import concat_records

    held = {"uncompensated": record(loop, region, heldout=True),
            "compensated": record(loop, region, heldout=True, compensator=comp, mbnn=arrays)}
    union = (concat_records(sets["uncompensated"], sets["compensated"]),
             concat_records(held["uncompensated"], held["compensated"]))
    fits = {"the compensated records": (sets["compensated"], held["compensated"], True),
            "both sets": (*union, True), "both sets, from the identified init": (*union, False)}
    print(f"| trained {epochs} epochs on | E after 10 / 25 / 50 / {epochs} epochs | uncompensated: training / held-out "
          "| compensated: training / held-out |")
    print("|---|---|---|---|")
    for name, (train, heldout, warm) in fits.items():
        cfg = TrainConfig(plant=plant, model=before.cfg,
                          region=replace(region, max_epochs=epochs, min_epochs=epochs),
                          optim=OptimConfig.preset("lm"), tensorboard=False, patience=0)
        initial = SimpleNamespace(model=before, init_report=ck["history"]["init_report"]) if warm else None
        res = fit(cfg, records=(train, heldout), initial=initial, progress=False)
        h = res.history["cost"]
        with torch.no_grad():
            e = {k: [float(cost(res.model, res.nominal, r)) for r in (sets[k], held[k])] for k in sets}
        print(f"| {name} | {' / '.join(f'{h[i - 1]:.4f}' for i in (10, 25, 50, epochs) if i <= len(h))} | "
              f"{e['uncompensated'][0]:.4f} / {e['uncompensated'][1]:.4f} | "
              f"{e['compensated'][0]:.4f} / {e['compensated'][1]:.4f} |")


def reverse_length_round(run: str, durations: list[float], out: str) -> None:
    """An eq 25 round for the chosen reversal network of a ``reproduce.py plant=realistic`` run on region=reverse's
    commands of each duration D (s), recorded with the chosen pair in the loop (the chosen blend), 10 epochs of
    Levenberg-Marquardt from that network (reproduce's budget for a network of the chosen settings); each snapshot
    (1, 2, 3, 5, 10 epochs) is paired with the chosen start network and scored on reproduce's validation set, with
    the paired difference to the chosen pair and its 95 % t-interval. The runs go to OUT/D<D>/."""
    import dataclasses
    import math
    from types import SimpleNamespace

    import numpy as np
    from hydra import compose, initialize_config_dir
    from scipy import stats

    import lugre_torch as lt
    from lugre_torch.cli.config import to_schema
    from lugre_torch.cli.store import register
    from lugre_torch.experiments.baselines import mbnn_compensator
    from lugre_torch.experiments.reproduce import ReproduceConfig, Selection, _budget, train_network
    from lugre_torch.learning.checkpoint import load_checkpoint
    from lugre_torch.learning.mbnn import pair_arrays
    from lugre_torch.learning.records import record

    torch.set_num_threads(2)
    register()  # the schemas compose() needs
    d = Path(run)
    with initialize_config_dir(config_dir=str(Path(__file__).resolve().parents[1] / "configs"), version_base="1.3"):
        cfg = to_schema(compose("reproduce", overrides=["plant=realistic"]), ReproduceConfig)
    ch = json.loads((d / "results.json").read_text())["selection"]["chosen"]
    cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, inputs=ch["inputs"],
                                                             identify_plant=ch["identify_plant"]))
    start, reverse = lt.load_model(d / "selected_start.pt"), lt.load_model(d / "selected_reverse.pt")
    init_report = load_checkpoint(d / "selected_reverse.pt")["history"].get("init_report", {})
    blend = dataclasses.replace(cfg.blend, default=ch["blend_default"], t1=ch["blend_t1"], t2=ch["blend_t2"])
    comp = mbnn_compensator("mbnn_state" if blend.default == "state" else "mbnn_time", blend, cfg.plant)
    loop = cfg.plant.loop(cfg.sensors, cfg.controller)
    validator = Selection(cfg).validator
    score, phases = validator.scores({"chosen": (comp, pair_arrays(start, reverse))}, by_phase=True)
    ref = np.array(phases["chosen"])
    print(f"the chosen pair: {score['chosen']:.4f}", flush=True)
    keep = [1, 2, 3, 5, 10]
    for dur in durations:
        region = dataclasses.replace(cfg.reverse_region, duration=dur)
        arrays = pair_arrays(start, reverse)
        recs = tuple(record(loop, region, heldout=h, compensator=comp, mbnn=arrays) for h in (False, True))
        tc = _budget(dataclasses.replace(cfg, reverse_region=region), "reverse", ch["input_lead"], max(keep), False)
        run_ = train_network(tc, Path(out) / f"D{dur:g}", recs, set(keep),
                             initial=SimpleNamespace(model=reverse, init_report=init_report))
        scores, phases = validator.scores({e: (comp, pair_arrays(start, run_.model(e))) for e in keep}, by_phase=True)
        for e in keep:
            diff = np.array(phases[e]) - ref
            h = stats.t.ppf(0.975, diff.size - 1) * diff.std(ddof=1) / math.sqrt(diff.size)
            print(f"D = {dur:g} s, epoch {e}: {scores[e]:.4f} ({diff.mean():+.4f} +- {h:.4f})", flush=True)


def literal_init_fit(joint_iters: int) -> None:
    """The friction RMS (N) with which plain nets (model.residual=false) hold the analytic LuGre after
    ``fit_analytic``: nets of v alone (experiment=paper_literal) and with |v| (model.abs_input), 10 and 20
    neurons, for the LuGre identified on region=reverse's records (Fc, sigma0, sigma1 as train.py's
    identified_lugre; Fs, vs Table 1's); ``joint_iters`` Levenberg-Marquardt iterations of the joint fit."""
    from lugre_torch.learning.mbnn import LuGreMBNN, MBNNConfig
    from lugre_torch.physics.loop import PlantConfig

    torch.set_num_threads(1)
    plant = PlantConfig()
    lugre = replace(plant.nominal.friction, Fc=16.28, sigma0=1.57e6, sigma1=1.816e4)  # train.py's identified_lugre
    for abs_input in (False, True):
        for hidden in (10, 20):
            cfg = MBNNConfig(residual=False, abs_input=abs_input, init="analytic", input_lead=0.0,
                             identify_plant=False, hidden=hidden)
            torch.manual_seed(0)  # the nets' hidden layers, as train.py's seed=0 draws them
            err = LuGreMBNN(cfg, lugre, plant.dt, False).fit_analytic(lugre, joint_iters=joint_iters)
            print(f"inputs {'v, |v|' if abs_input else 'v'}, {hidden} neurons: friction RMS {err['friction_rms_N']:.3f} N "
                  f"({err['friction_rms_N_before_joint']:.2f} N before the joint fit)", flush=True)


def main() -> None:
    if len(sys.argv) < 2:
        raise SystemExit(__doc__)
    if sys.argv[1] == "curves":
        curves(sys.argv[2], sys.argv[3:])
    elif sys.argv[1] == "start_phases":
        start_phases(int(sys.argv[2]) if len(sys.argv) > 2 else 8)
    elif sys.argv[1] == "reverse_prior_phases":
        reverse_prior_phases(int(sys.argv[2]), sys.argv[3:])
    elif sys.argv[1] == "reverse_true_lugre":
        reverse_true_lugre(int(sys.argv[2]) if len(sys.argv) > 2 else 8)
    elif sys.argv[1] == "reverse_phases":
        if "--" not in sys.argv[3:] or len(sys.argv) < 3 or not sys.argv[2].isdigit():
            raise SystemExit("usage: python docs/thresholds.py reverse_phases K A_DIR [A_DIR ...] -- B_DIR [B_DIR ...]")
        cut = sys.argv.index("--")
        reverse_phases(int(sys.argv[2]), sys.argv[3:cut], sys.argv[cut + 1:])
    elif sys.argv[1] == "reverse_spread_phases":
        if len(sys.argv) != 5 or not (sys.argv[2].isdigit() and sys.argv[3].isdigit() and int(sys.argv[3]) >= 1):
            raise SystemExit("usage: python docs/thresholds.py reverse_spread_phases SEED P OUT_DIR (SEED >= 0, P >= 1)")
        reverse_spread_phases(int(sys.argv[2]), int(sys.argv[3]), sys.argv[4])
    elif sys.argv[1] == "round_records":
        if len(sys.argv) not in (3, 4) or (len(sys.argv) == 4 and not sys.argv[3].isdigit()):
            raise SystemExit("usage: python docs/thresholds.py round_records RUN_DIR [EPOCHS] (RUN_DIR: a reproduce.py "
                             "plant=realistic run; EPOCHS >= 0)")
        round_records(sys.argv[2], int(sys.argv[3]) if len(sys.argv) == 4 else 0)
    elif sys.argv[1] == "reverse_length_round":
        if len(sys.argv) != 5:
            raise SystemExit("usage: python docs/thresholds.py reverse_length_round RUN_DIR D[,D...] OUT_DIR (RUN_DIR: a "
                             "reproduce.py plant=realistic run; D: reversal record lengths, s)")
        reverse_length_round(sys.argv[2], [float(x) for x in sys.argv[3].split(",")], sys.argv[4])
    elif sys.argv[1] == "literal_init_fit":
        literal_init_fit(int(sys.argv[2]) if len(sys.argv) > 2 else 30)
    else:
        raise SystemExit(__doc__)


if __name__ == "__main__":
    from lugre_torch.errors import ConfigError

    try:
        main()
    except ConfigError as exc:  # a missing or refused checkpoint: one line, exit 2
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
