"""Is a table converged in the plant's integration? (``scripts/convergence.py``)

Tables 2-5 (or any cases) are run twice on the same networks and encoder phases: at the configured
integration (``plant.integrator``) and at a much finer reference (``reference``: by default ROS2 with a
100x tighter tolerance and at most 20 sub-steps a sample). For every case, region, compensator and index the
phase means are compared paired phase by phase: d_i = E_i(default) - E_i(reference), its mean and the
half-width of its 95 % t-interval. A cell is converged when |mean d| <= ``max_change`` x the reference's mean
**and** |mean d| <= the paired interval's half-width, or |mean d| is below ``negligible`` (0.5 %) of the mean:
the paired interval flags any systematic bias, however small, once the phases agree closely (a finite tolerance
always has one), and 0.5 % is far below the 2 % asked and below the tables' last digit. Every count is reported,
and each row says whether its change also lies inside the figure's own 95 % interval.
"""
from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import require
from ..files import write_text
from ..physics.integrate import IntegratorConfig
from ..physics.metrics import paired
from .compensate import CompensateConfig, Networks, evaluate, networks_from_checkpoints
from ..report.tables import pm

CHECKED = ["mbnn", "oracle", "identified_lugre"]  # the columns whose convergence is required


@dataclass
class ConvergenceConfig(CompensateConfig):
    reference: IntegratorConfig = field(default_factory=lambda: IntegratorConfig("ros2", 0.001, 20, 200000))
    checked: list[str] = field(default_factory=lambda: list(CHECKED))  # the compensators whose cells must converge
    max_change: float = 0.02  # the largest relative change of a checked phase mean
    negligible: float = 0.005  # a relative change below this counts as converged, intervals or not

    def validate(self, checkpoints: bool = True) -> "ConvergenceConfig":
        super().validate(checkpoints)
        self.reference.validate("reference")
        require(0 < self.max_change < 1, "max_change", "in (0, 1)", self.max_change)
        require(0 <= self.negligible <= self.max_change, "negligible", f"in [0, max_change = {self.max_change}]",
                self.negligible)
        return self


def compare(default: dict, reference: dict, checked: list[str], max_change: float,
            negligible: float = 0.005) -> dict[str, Any]:
    """Rows per case, region, compensator and index: the phase means at both integrations, the paired difference
    and its interval, the relative change, and (for ``checked`` compensators) whether the cell is converged."""
    rows = []
    for case, data in reference["cases"].items():
        for region, comps in data["regions"].items():
            for name, ref in comps.items():
                got = default["cases"][case]["regions"][region][name]
                for k in ("emax", "erms"):
                    d, hw = paired(got[f"{k}_phases"], ref[f"{k}_phases"])
                    rel = abs(d) / ref[k] if ref[k] > 0 else float("nan")
                    own = ref.get(f"{k}_ci95", float("nan"))
                    row = {"case": case, "region": region, "compensator": name, "index": k, "default": got[k],
                           "reference": ref[k], "reference_ci95": own, "diff": d, "diff_ci95": hw,
                           "relative_change": rel, "inside_interval": bool(abs(d) <= hw) if hw == hw else abs(d) == 0.0,
                           "inside_figure_interval": bool(abs(d) <= own) if own == own else abs(d) == 0.0}
                    if name in checked:
                        row["converged"] = bool(rel <= max_change and (rel <= negligible or row["inside_interval"]))
                    rows.append(row)
    mine = [r for r in rows if "converged" in r]
    return {"rows": rows, "checked": list(checked), "max_change": max_change, "negligible": negligible,
            "converged": all(r["converged"] for r in mine),
            "worst_relative_change": max((r["relative_change"] for r in mine), default=0.0),
            "cells_outside_interval": sum(not r["inside_interval"] for r in mine),
            "cells_outside_both_intervals": sum(not (r["inside_interval"] or r["inside_figure_interval"]) for r in mine),
            "cells_not_negligible_outside_interval": sum(not r["inside_interval"] and r["relative_change"] > negligible
                                                         for r in mine),
            "cells_checked": len(mine)}


def run(cfg: ConvergenceConfig, nets: Networks, progress: bool = True) -> dict[str, Any]:
    """The cases at both integrations (robustness variants left out) and their comparison."""
    base = dataclasses.replace(cfg, robustness=dataclasses.replace(cfg.robustness, enabled=False))
    fine = dataclasses.replace(base, plant=dataclasses.replace(cfg.plant, integrator=cfg.reference))
    t0 = time.time()
    default, _ = evaluate(base, nets, progress)
    t1 = time.time()
    reference, _ = evaluate(fine, nets, progress)
    t2 = time.time()
    out = compare(default, reference, cfg.checked, cfg.max_change, cfg.negligible)
    out.update(integrator=dataclasses.asdict(cfg.plant.integrator), reference_integrator=dataclasses.asdict(cfg.reference),
               phases=default["phases"], wall_time_s={"default": t1 - t0, "reference": t2 - t1})
    return out


def markdown(out: dict[str, Any]) -> str:
    lines = ["# Convergence of the phase means in the plant's integration", "",
             f"Default {out['integrator']}, reference {out['reference_integrator']}, {out['phases']['count']} encoder "
             f"phases. A checked cell ({', '.join(out['checked'])}) is converged when its phase mean moves by at most "
             f"{100 * out['max_change']:g} % and by no more than the 95 % interval of the paired difference, or by "
             "less than a negligible "
             f"{100 * out.get('negligible', 0.005):g} %. "
             f"Converged: **{'yes' if out['converged'] else 'no'}** (worst change "
             f"{100 * out['worst_relative_change']:.2f} %, {out['cells_outside_interval']} of {out['cells_checked']} "
             f"checked cells outside the paired interval, {out['cells_not_negligible_outside_interval']} of them by more "
             f"than {100 * out.get('negligible', 0.005):g} %). Wall time: default {out['wall_time_s']['default']:.1f} s, "
             f"reference {out['wall_time_s']['reference']:.1f} s.", "",
             "| case | region | compensator | index | default (mm/s) | reference (mm/s) | difference (mm/s) | change % "
             "| converged |", "|---|---|---|---|---|---|---|---|---|"]
    for r in out["rows"]:
        mark = {True: "yes", False: "**no**"}.get(r.get("converged"), "-")
        lines.append(f"| {r['case']} | {r['region']} | {r['compensator']} | {r['index']} | {r['default']:.4f} | "
                     f"{r['reference']:.4f} | {pm(r['diff'], r['diff_ci95'], 4)} | {100 * r['relative_change']:.2f} "
                     f"| {mark} |")
    return "\n".join(lines) + "\n"


def main(cfg: ConvergenceConfig, out_dir: Path) -> dict[str, Any]:
    nets = networks_from_checkpoints(cfg.start_checkpoint, cfg.reverse_checkpoint, cfg.plant)
    out = run(cfg, nets)
    write_text(out_dir / "convergence.json", json.dumps(out, indent=2))
    md = markdown(out)
    write_text(out_dir / "convergence.md", md)
    print(md.split("\n\n")[1])
    return out
