"""The body of ``scripts/summarize.py DIR``: one table of a whole sweep (train, reproduce or compensate jobs).

A job is a directory under DIR holding Hydra's ``.hydra/`` (its ``overrides.yaml`` and ``config.yaml``) and its
script's outputs: ``metrics.json`` (train.py), ``summary.json`` and ``results.json`` (reproduce.py),
``results.json`` (compensate.py). A job whose files are missing or unreadable, or a sweep job that failed (its
``error.json``), is skipped with one warning line on stderr; the rest are summarised. Written into the run
directory, after every job was read:

- ``sweep.csv``: one row per job: its overrides (seeds as resolved values), its final metrics and, for
  reproduce and compensate jobs, the Table 2-5 cells (``tableN.REGION.INDEX.reduction_pct``: (E1 - E2) / E1 in
  %, E1 without and E2 with the MBNN; ``.mbnn_mm_s``: E2 in mm/s; ``.beats_paper``: reduction >= the paper's);
- ``sweep.md``: the jobs grouped by every swept key but the seeds (a key whose last component is ``seed``):
  n, mean, std (sample, n - 1), min and max over the seeds of every metric, and for Tables 2-5 the headline
  table (mean +- std, the worst seed, whether every seed beats the paper);
- ``cost_vs_neurons.png`` (final training cost E, eq 25 in (mm/s)^2, against the neurons per net) and
  ``table_cells.png`` (each Table 2-5 reduction with its spread over seeds, beside the paper's).
"""
from __future__ import annotations

import csv
import io
import json
import math
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

import yaml

from ..errors import ConfigError, require
from ..report.paper import PAPER

SCRIPTS = ("train", "reproduce", "compensate")
# Tables 2-5: (cell id, results.json case, region, index); the cell id names the paper's table
CELLS = [(f"table{2 if index == 'emax' else 3}.{region}.{index}", "table2_3", region, index)
         for index in ("emax", "erms") for region in ("start", "reversal_1", "reversal_2")]
CELLS += [(f"table4.start.{index}", "table4", "start", index) for index in ("emax", "erms")]
CELLS += [(f"table5.reversal.{index}", "table5", "reversal", index) for index in ("emax", "erms")]
TRAIN_KEYS = ("cost", "heldout_cost", "initial_cost", "epochs", "converged", "threshold", "wall_time_s")


@dataclass
class SummarizeConfig:
    dir: str = ""  # a multirun (or run) directory of train.py, reproduce.py or compensate.py jobs
    plots: bool = True  # cost_vs_neurons.png and table_cells.png
    overwrite: bool = False  # allow a new run into a directory that holds a finished run's outputs

    def validate(self) -> "SummarizeConfig":
        require(self.dir != "", "dir", "a sweep directory (python scripts/summarize.py DIR)", self.dir)
        require(Path(self.dir).is_dir(), "dir", "an existing directory", self.dir)
        return self


def is_seed_key(key: str) -> bool:
    return key.rsplit(".", 1)[-1] == "seed"


def _warn(job: str, why: str) -> None:
    print(f"warning: {job}: {why}; skipped", file=sys.stderr)


def _read_json(path: Path) -> dict:
    """The JSON object in path; ValueError (with the file's name) if it is missing or not a JSON object."""
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"{path.name} is missing") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path.name} is unreadable ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path.name} is not a JSON object")
    return data


def _number(x: Any) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise ValueError(f"not a number: {x!r}")
    return float(x)


def table_cells(results: dict) -> dict[str, Any]:
    """The Table 2-5 cells of a results.json: reduction % (paired over the encoder phases) and its 95 % half-width,
    the MBNN's error (mm/s, the phase mean) and its half-width, beats the paper (at the interval's worse end)."""
    from ..report.tables import cell_reduction

    out: dict[str, Any] = {}
    cases = results["cases"]
    for cell, case, region, index in CELLS:
        if case not in cases:
            continue
        comp = cases[case]["regions"][region]
        _number(comp["none"][index])
        with_ = _number(comp["mbnn"][index])
        red, hw = cell_reduction(comp, "mbnn", index)
        out[f"{cell}.reduction_pct"] = red
        out[f"{cell}.reduction_pct_ci95"] = hw
        out[f"{cell}.mbnn_mm_s"] = with_
        out[f"{cell}.mbnn_mm_s_ci95"] = comp["mbnn"].get(f"{index}_ci95", float("nan"))
        out[f"{cell}.beats_paper"] = bool(red - (hw if math.isfinite(hw) else 0.0) >= PAPER[case][region][index][2])
    if not out:
        raise ValueError("results.json holds none of Tables 2-5")
    return out


def _train_metrics(m: dict, prefix: str = "") -> dict[str, Any]:
    row = {f"{prefix}{k}": m[k] for k in TRAIN_KEYS if k in m}
    _number(m["cost"])  # the one a training row must have
    if isinstance(m.get("hidden"), list) and m["hidden"]:
        row[f"{prefix}neurons"] = m["hidden"][0]
    return row


def job_metrics(script: str, job: Path) -> dict[str, Any]:
    """The final metrics of one job (ValueError or KeyError if its files are missing or malformed)."""
    if script == "train":
        return _train_metrics(_read_json(job / "metrics.json"))
    row: dict[str, Any] = {}
    if script == "reproduce":
        training = _read_json(job / "summary.json")["training"]
        for region in ("start", "reverse"):
            row.update(_train_metrics(training[region], f"{region}."))
    row.update(table_cells(_read_json(job / "results.json")))
    return row


def _job_script(hydra_dir: Path) -> Optional[str]:
    from omegaconf import OmegaConf

    try:
        return str(OmegaConf.load(hydra_dir / "hydra.yaml").hydra.job.name)
    except Exception:  # noqa: BLE001  (any unreadable hydra.yaml: the job is reported and skipped)
        return None


def _job_error(job: Path) -> Optional[str]:
    """The one-line error of a sweep job that failed (its error.json), or None."""
    from ..files import JOB_ERROR

    try:
        return str(json.loads((job / JOB_ERROR).read_text()).get("error", "see its log"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError, AttributeError):
        return "see its log"


def collect(root: Path) -> tuple[list[dict[str, Any]], list[str]]:
    """One row per readable job under root (sorted by path, job numbers numerically) and the override keys."""
    from omegaconf import OmegaConf

    def order(p: Path):
        return [(0, int(s), "") if s.isdigit() else (1, 0, s) for s in p.relative_to(root).parts]

    rows, keys = [], []
    for hydra_dir in sorted(root.rglob(".hydra"), key=lambda p: order(p.parent)):
        job = hydra_dir.parent
        name = str(job.relative_to(root)) if job != root else "."
        script = _job_script(hydra_dir)
        if script == "summarize":
            continue  # a summary written beside the sweep
        failed = _job_error(job)
        if failed is not None:  # a sweep job that stopped (its error.json, sweep.py): its error, not "missing"
            _warn(name, f"the job failed ({failed})")
            continue
        if script not in SCRIPTS:
            _warn(name, f"not a {', '.join(SCRIPTS)} job (.hydra/hydra.yaml names {script!r})")
            continue
        try:
            # as Hydra wrote them (it escapes interpolations: $\{seed\}), shown as typed
            overrides = [str(o).replace("$\\{", "${").replace("\\}", "}")
                         for o in yaml.safe_load((hydra_dir / "overrides.yaml").read_text()) or []]
            config = OmegaConf.load(hydra_dir / "config.yaml")
            metrics = job_metrics(script, job)
        except (ValueError, KeyError, TypeError, OSError, yaml.YAMLError) as exc:
            why = str(exc) if isinstance(exc, ValueError) else f"{type(exc).__name__}: {exc}"
            _warn(name, why)
            continue
        except Exception as exc:  # noqa: BLE001  (a malformed .hydra/*.yaml)
            _warn(name, f".hydra is unreadable ({str(exc).splitlines()[0]})")
            continue
        row: dict[str, Any] = {"job": name, "script": script}
        for o in overrides:
            key, _, value = o.partition("=")
            key = key.lstrip("+~")
            if key.startswith("hydra"):
                continue
            row[key] = value
            keys.append(key)
        for key in ("seed", "region.seed", "start_region.seed", "reverse_region.seed"):
            try:
                value = OmegaConf.select(config, key, throw_on_missing=False)
            except Exception:  # noqa: BLE001
                value = None
            if value is not None:
                row[key] = value  # resolved (e.g. start_region.seed=${seed} -> 3)
                keys.append(key)
        rows.append({**row, **metrics})
    return rows, list(dict.fromkeys(keys))


def swept_keys(rows: list[dict], keys: list[str]) -> list[str]:
    """The override keys whose value differs between jobs."""
    return [k for k in keys if len({str(r.get(k)) for r in rows}) > 1]


def groups(rows: list[dict], keys: list[str]) -> dict[tuple, list[dict]]:
    """The jobs grouped by script and every swept key but the seeds."""
    by = [k for k in swept_keys(rows, keys) if not is_seed_key(k)]
    out: dict[tuple, list[dict]] = {}
    for r in rows:
        out.setdefault((("script", r["script"]),) + tuple((k, r.get(k)) for k in by), []).append(r)
    return out


def spread(values: list[float]) -> dict[str, float]:
    """n, mean, sample std (n - 1; nan for one value), min and max."""
    n = len(values)
    if not all(math.isfinite(v) for v in values):  # a half-width of a one-phase run is NaN: so is its spread
        nan = float("nan")
        return {"n": n, "mean": nan, "std": nan, "min": nan, "max": nan}
    return {"n": n, "mean": statistics.fmean(values), "std": statistics.stdev(values) if n > 1 else float("nan"),
            "min": min(values), "max": max(values)}


def _label(group: tuple) -> str:
    return ", ".join(f"{k}={v}" for k, v in group)


def _seed_label(row: dict, seed_keys: list[str]) -> str:
    return ", ".join(f"{k}={row[k]}" for k in seed_keys if k in row) or row["job"]


def _fmt(x: Any) -> str:
    if isinstance(x, float):
        return "nan" if math.isnan(x) else f"{x:.4g}"
    return str(x)


def metric_columns(rows: list[dict], keys: list[str]) -> list[str]:
    skip = set(keys) | {"job", "script"}
    cols = list(dict.fromkeys(k for r in rows for k in r if k not in skip))
    return [c for c in cols if not c.endswith(".beats_paper")
            and all(isinstance(r.get(c), (int, float)) for r in rows if c in r)]


def headline(members: list[dict], seed_keys: list[str]) -> list[str]:
    """Tables 2-5 over the group's seeds: mean +- std, the worst seed, and whether every seed beats the paper."""
    lines = ["| table | cell | paper: reduction % | ours: mean +- std % | worst seed: reduction % | best % | "
             "every seed beats the paper |", "|---|---|---|---|---|---|---|"]
    fails = []
    for cell, case, region, index in CELLS:
        col = f"{cell}.reduction_pct"
        have = [r for r in members if col in r]
        if not have:
            continue
        s = spread([r[col] for r in have])
        worst = min(have, key=lambda r: r[col])
        losers = [r for r in have if not r[f"{cell}.beats_paper"]]
        fails += [(cell, r) for r in losers]
        verdict = "yes" if not losers else "no: " + "; ".join(_seed_label(r, seed_keys) for r in losers)
        table, reg, idx = cell.split(".")
        std = f"{s['std']:.2f}" if s["n"] > 1 else "-"
        lines.append(f"| {table[5:]} ({idx.capitalize()}) | {reg.replace('_', ' ')} | {PAPER[case][region][index][2]:.2f} | "
                     f"{s['mean']:.2f} +- {std} | {s['min']:.2f} "
                     f"({_seed_label(worst, seed_keys)}) | {s['max']:.2f} | {verdict} |")
    n = len(members)
    if fails:
        lines += ["", f"Not every cell beats the paper for each of the {n} seeds: "
                  + "; ".join(f"{cell} at {_seed_label(r, seed_keys)} ({r[cell + '.reduction_pct']:.2f} %)"
                              for cell, r in fails) + "."]
    else:
        lines += ["", f"Every cell beats the paper's reduction for each of the {n} seeds (the worst seed included)."]
    return lines


def markdown(root: Path, rows: list[dict], keys: list[str]) -> str:
    swept = swept_keys(rows, keys)
    seed_keys = [k for k in keys if is_seed_key(k)]
    varied_seeds = [k for k in seed_keys if k in swept]
    lines = [f"# Sweep summary: {root}", "",
             f"{len(rows)} jobs; swept: {', '.join(swept) or 'nothing'}; grouped by every swept key but the seeds "
             f"(seeds varied: {', '.join(varied_seeds) or 'none'}). std: the sample standard deviation (n - 1). "
             "Costs in (mm/s)^2 (eq 25), tracking errors in mm/s, reductions in % ((E1 - E2) / E1, Tables 2-5).", ""]
    cols = metric_columns(rows, keys)
    for group, members in groups(rows, keys).items():
        lines += [f"## {_label(group)}", "",
                  f"{len(members)} jobs: {'; '.join(_seed_label(r, varied_seeds) for r in members)}", ""]
        if any(f"{c[0]}.reduction_pct" in r for r in members for c in CELLS):
            lines += ["### Tables 2-5 over the seeds", ""] + headline(members, varied_seeds) + [""]
        lines += ["### Every metric", "", "| metric | n | mean | std | min | max |", "|---|---|---|---|---|---|"]
        for c in cols:
            vals = [float(r[c]) for r in members if c in r and isinstance(r[c], (int, float))]
            if vals:
                s = spread(vals)
                lines.append(f"| {c} | {s['n']} | {_fmt(s['mean'])} | {_fmt(s['std'])} | {_fmt(s['min'])} | "
                             f"{_fmt(s['max'])} |")
        lines.append("")
    return "\n".join(lines)


def csv_text(rows: list[dict], keys: list[str]) -> str:
    cols = ["job", "script"] + keys
    cols += [c for c in dict.fromkeys(k for r in rows for k in r) if c not in cols]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({c: r.get(c, "") for c in cols})
    return buf.getvalue()


def plot_cost_vs_neurons(rows: list[dict], keys: list[str], path: Path) -> bool:
    """Final training cost against neurons per net, mean +- std over seeds per group and region; False if no data."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series: dict[str, dict[int, list[float]]] = {}
    thresholds: dict[str, float] = {}  # the paper's stop value of each series' region
    others = [k for k in swept_keys(rows, keys) if not is_seed_key(k) and k != "model.hidden"]
    for r in rows:
        for prefix in ("", "start.", "reverse."):
            if f"{prefix}neurons" in r and isinstance(r.get(f"{prefix}cost"), (int, float)):
                name = ", ".join([prefix.rstrip(".") or str(r.get("region", r.get("region.name", "train")))]
                                 + [f"{k}={r.get(k)}" for k in others])
                series.setdefault(name, {}).setdefault(int(r[f"{prefix}neurons"]), []).append(float(r[f"{prefix}cost"]))
                if isinstance(r.get(f"{prefix}threshold"), (int, float)):
                    thresholds[name] = float(r[f"{prefix}threshold"])
    if not series:
        return False
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name, by_n in series.items():
        ns = sorted(by_n)
        means = [statistics.fmean(by_n[n]) for n in ns]
        stds = [statistics.stdev(by_n[n]) if len(by_n[n]) > 1 else 0.0 for n in ns]
        line = ax.errorbar(ns, means, yerr=stds, marker="o", capsize=4, label=f"{name} (mean +- std)")
        for n in ns:
            ax.plot([n] * len(by_n[n]), by_n[n], ".", color=line[0].get_color(), alpha=0.5)
        if name in thresholds:
            ax.axhline(thresholds[name], ls="--", lw=0.8, color=line[0].get_color(), label=f"{name}: threshold")
    ax.set_yscale("log")
    ax.set_xticks(sorted({n for by_n in series.values() for n in by_n}))
    ax.set_xlabel("neurons per net (model.hidden)")
    ax.set_ylabel("final training cost E ((mm/s)^2)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def plot_table_cells(rows: list[dict], keys: list[str], path: Path) -> bool:
    """Each Table 2-5 reduction: every seed (dots), mean +- std (bar), the paper's (x); False if no data."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cells = [c for c in CELLS if any(f"{c[0]}.reduction_pct" in r for r in rows)]
    if not cells:
        return False
    grouped = [(g, m) for g, m in groups(rows, keys).items()
               if any(f"{c[0]}.reduction_pct" in r for r in m for c in cells)]
    fig, ax = plt.subplots(figsize=(10, 4.8))
    width = 0.8 / max(len(grouped), 1)
    for gi, (group, members) in enumerate(grouped):
        xs, means, stds = [], [], []
        for i, (cell, *_rest) in enumerate(cells):
            vals = [r[f"{cell}.reduction_pct"] for r in members if f"{cell}.reduction_pct" in r]
            if not vals:
                continue
            x = i - 0.4 + width * (gi + 0.5)
            xs.append(x), means.append(statistics.fmean(vals))
            stds.append(statistics.stdev(vals) if len(vals) > 1 else 0.0)
            ax.plot([x] * len(vals), vals, ".", color="0.3", alpha=0.6)
        ax.bar(xs, means, width * 0.9, yerr=stds, capsize=3, alpha=0.6,
               label=(_label(group[1:]) or "ours") + " (mean +- std over seeds; dots: each seed)")
    ax.plot(range(len(cells)), [PAPER[case][region][index][2] for _, case, region, index in cells], "rx", ms=9,
            label="paper")
    ax.set_xticks(range(len(cells)))
    ax.set_xticklabels(["T{}\n{}\n{}".format(c[0][5], c[2].replace("_", " "), c[3].capitalize()) for c in cells],
                       fontsize=8)
    ax.set_ylabel("error reduction with the MBNN (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def main(cfg: SummarizeConfig, out: Path) -> dict:
    """Read every job under cfg.dir, then write sweep.csv, sweep.md and the figures into out."""
    root = Path(cfg.dir)
    rows, keys = collect(root)
    if not rows:
        raise ConfigError(f"dir: no readable {', '.join(SCRIPTS)} job outputs under {str(root)!r} (a job is a "
                          "directory with .hydra/ and its metrics.json, or summary.json and results.json)")
    md = markdown(root, rows, keys)
    text = csv_text(rows, keys)
    (out / "sweep.csv").write_text(text)
    (out / "sweep.md").write_text(md + "\n")
    figures = []
    if cfg.plots:
        if plot_cost_vs_neurons(rows, keys, out / "cost_vs_neurons.png"):
            figures.append("cost_vs_neurons.png")
        if plot_table_cells(rows, keys, out / "table_cells.png"):
            figures.append("table_cells.png")
    print(md)
    print(f"{len(rows)} jobs -> {out / 'sweep.csv'}, {out / 'sweep.md'}" + "".join(f", {f}" for f in figures))
    return {"rows": rows, "keys": keys, "figures": figures}
