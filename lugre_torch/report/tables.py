"""Paper-style Markdown tables from results.json (mm/s), with the paper's numbers beside ours."""
from __future__ import annotations

import math

from ..physics.metrics import mean_ci95, paired
from .paper import PAPER

REGION_NAMES = {"start": "Motion start", "reversal_1": "1st reversal", "reversal_2": "2nd reversal",
                "reversal": "Reversal"}
# the columns beside the MBNN in the paper-style tables: (compensator, header), shown when the results hold it
REFERENCES = (("oracle", "oracle"), ("oracle_lead", "oracle, input lead"), ("identified_lugre", "identified LuGre"),
              ("mbnn_inputs", "MBNN with model.inputs"), ("true_friction", "true friction"))


def _fmt_pct(x) -> str:
    return "-" if x is None else f"{100 * x:.1f}"


def pm(mean: float, hw: float, digits: int = 2) -> str:
    """'mean ± half-width' (the half-width left out where it is not known)."""
    if hw is None or not math.isfinite(hw):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {hw:.{digits}f}"


def _phases(cell: dict, index: str):
    """A figure's per-phase values (a results.json cell), or its one value."""
    return cell.get(f"{index}_phases", [cell[index]])


def cell_reduction(comp: dict, name: str, index: str) -> tuple[float, float]:
    """The reduction % of ``name`` against 'none' (Tables 2-5: 100 (E_none - E) / E_none), paired over the phases,
    with its 95 % half-width."""
    return paired(_phases(comp[name], index), _phases(comp["none"], index), "reduction")


def cell_ratio(comp: dict, name: str, ref: str, index: str) -> tuple[float, float]:
    """E_name / E_ref, paired over the phases, with its 95 % half-width."""
    return paired(_phases(comp[name], index), _phases(comp[ref], index), "ratio")


def _row(label, paper, comp, index, refs):
    """One row: the paper's numbers, ours (phase means ± 95 % half-widths), and the MBNN against the references
    (paired ratios); '>= paper' holds when the reduction's interval lies at or above the paper's."""
    none, mbnn = comp["none"], comp["mbnn"]
    red, red_hw = cell_reduction(comp, "mbnn", index)
    ok = "yes" if red - (red_hw if math.isfinite(red_hw) else 0.0) >= paper[2] else "no"
    cells = [f"{label}", f"{paper[0]:.2f}", f"{paper[1]:.2f}", f"{paper[2]:.2f}",
             pm(none[index], none.get(f"{index}_ci95")), pm(mbnn[index], mbnn.get(f"{index}_ci95")),
             pm(red, red_hw, 1), ok]
    for name in refs:
        ref = comp.get(name)
        if ref is None:
            cells += ["-", "-"]
            continue
        cells += [pm(ref[index], ref.get(f"{index}_ci95")), pm(*cell_ratio(comp, "mbnn", name, index))]
    return "| " + " | ".join(cells) + " |"


def _header(refs) -> str:
    head = ["", "paper: without (mm/s)", "paper: with (mm/s)", "paper: reduction %", "ours: without (mm/s)",
            "ours: MBNN (mm/s)", "ours: reduction %", ">= paper"]
    for name in refs:
        label = dict(REFERENCES)[name]
        head += [f"{label} (mm/s)", f"MBNN / {label}"]
    return "| " + " | ".join(head) + " |\n|" + "---|" * len(head)


def _present(cases: dict) -> list[str]:
    """The reference compensators that the results hold (in REFERENCES order)."""
    names = {name for data in cases.values() for comp in data["regions"].values() for name in comp}
    return [name for name, _ in REFERENCES if name in names]


def results_markdown(results: dict) -> str:
    cases = results["cases"]
    refs = _present(cases)
    plant = results.get("plant", "")
    phases = results.get("phases", {})
    about = (f"Plant: `{plant}` (simulated: {results.get('plant_simulated', '')}). Velocity tracking error indices "
             "(eqs 43-44) in mm/s. 'without' = no compensation, 'MBNN' = both networks blended (the default blend), "
             "'oracle' = LuGre observer with the true plant's parameters on v_meas, 'oracle, input lead' = the same on "
             "v_meas advanced as the MBNN's input (model.input_lead), 'identified LuGre' = the MBNN's prior alone (the "
             "identified analytic LuGre in the MBNN's discretization), 'true friction' = the true plant's friction at "
             "its true state at each sample instant fed forward (not realizable). Every figure is the mean over "
             f"{phases.get('count', 1)} encoder phases (the count grid shifted by stratified fractions of one count) "
             "± the half-width of its 95 % t-interval; reductions and ratios are paired phase by phase. '>= paper': "
             "the reduction's interval lies at or above the paper's reduction.")
    lines = ["# LuGre MBNN compensation: the paper's Tables 2-5", "", about,
             f"Windows (s): {results.get('windows_s', {})}", ""]
    lines += selection_markdown(results)
    titles = [("table2_3", "emax", "Table 2: maximum tracking error, 40 sin(pi t) mm/s"),
              ("table2_3", "erms", "Table 3: RMS tracking error, 40 sin(pi t) mm/s")]
    for case, index, title in titles:
        if case not in cases:
            continue
        lines += [f"## {title}", "", _header(refs)]
        for region, comp in cases[case]["regions"].items():
            lines.append(_row(REGION_NAMES.get(region, region), PAPER[case][region][index], comp, index, refs))
        lines.append("")
    for case, title in (("table4", "Table 4: 40 sin(0.4 pi t) mm/s, motion start"),
                        ("table5", "Table 5: 70 sin(2 pi t) mm/s, reversal")):
        if case not in cases:
            continue
        lines += [f"## {title}", "", _header(refs)]
        for region, comp in cases[case]["regions"].items():
            for index, label in (("emax", "E_max"), ("erms", "E_rms")):
                lines.append(_row(label, PAPER[case][region][index], comp, index, refs))
        lines.append("")
    lines += every_compensator("Every compensator", cases)
    lines += validation_markdown(results)
    rob = results.get("robustness")
    if rob:
        lines += ["## Robustness (Table 2-3 case)", "",
                  "| variant | region | none E_max / E_rms | oracle | MBNN time blend | MBNN state blend |",
                  "|---|---|---|---|---|---|"]
        for variant, data in rob.items():
            if variant == "description":
                continue
            for region, comp in data["regions"].items():
                cells = [f"{pm(comp[k]['emax'], comp[k].get('emax_ci95'))} / "
                         f"{pm(comp[k]['erms'], comp[k].get('erms_ci95'))}"
                         for k in ("none", "oracle", "mbnn_time", "mbnn_state")]
                lines.append(f"| {variant} | {region} | " + " | ".join(cells) + " |")
        lines.append("")
        for variant, text in rob.get("description", {}).items():
            lines.append(f"- {variant}: {text}")
        lines.append("")
    return "\n".join(lines)


def every_compensator(title: str, cases: dict) -> list[str]:
    """A row per case, region and compensator: E_max, E_rms (phase means ± 95 % half-widths) and their reductions
    against no compensation (paired over the phases)."""
    head = "| case | region | compensator | E_max (mm/s) | E_rms (mm/s) | E_max reduction % | E_rms reduction % |"
    rule = "|---|---|---|---|---|---|---|"
    lines = [f"## {title}", "", head, rule]
    for case, data in cases.items():
        for region, comp in data["regions"].items():
            for name, val in comp.items():
                lines.append(f"| {case} | {region} | {name} | {pm(val['emax'], val.get('emax_ci95'), 3)} | "
                             f"{pm(val['erms'], val.get('erms_ci95'), 3)} | "
                             f"{pm(*cell_reduction(comp, name, 'emax'), 1)} | "
                             f"{pm(*cell_reduction(comp, name, 'erms'), 1)} |")
    lines.append("")
    return lines


def selection_markdown(results: dict) -> list[str]:
    """What the validation set chose (reproduce.py's results.json 'selection'), before the test tables."""
    sel = results.get("selection")
    if not sel:
        return []
    lines = ["## Settings chosen on the validation set", "",
             f"Rule: {sel['rule']}", "", "| setting | candidates | chosen | hand-picked before |", "|---|---|---|---|"]
    for key, chosen in sel["chosen"].items():
        lines.append(f"| {key} | {sel['candidates'].get(key, '-')} | **{chosen}** | {sel['hand_picked'].get(key, '-')} |")
    lines.append("")
    lines.append("Each candidate's validation score, and its paired difference to the stage's reference ± the 95 % "
                 "half-width (a candidate replaces the reference only when the whole interval is below 0):")
    lines.append("")
    for stage, rows in sel.get("scores", {}).items():
        if isinstance(rows, list) and rows:
            lines.append(f"- {stage}: " + "; ".join(
                f"{r['setting']}: {r['score']:.4f}" + (f" ({pm(r['diff_vs_reference'], r.get('diff_ci95'), 4)})"
                                                       if "diff_vs_reference" in r else "") for r in rows))
    lines.append("")
    return lines


def validation_markdown(results: dict) -> list[str]:
    """The validation table (the chosen settings on the validation commands), apart from the test tables."""
    val = results.get("validation")
    if not val:
        return []
    lines = ["## Validation set (the commands the settings were chosen on; not Tables 2-5)", "",
             f"Score of each compensator ({val['score_rule']}; lower is better, 'none' = 1):", "",
             "| compensator | validation score (mean ± 95 % half-width over the encoder phases) |", "|---|---|"]
    for name, score in val["scores"].items():
        _m, hw = mean_ci95(val.get("scores_by_phase", {}).get(name, [score]))
        lines.append(f"| {name} | {pm(score, hw, 4)} |")
    lines.append("")
    lines += ["| case | command | regions (s) |", "|---|---|---|"]
    for case, data in val["cases"].items():
        lines.append(f"| {case} | {data['command']} | {val['windows_s'][case]} |")
    lines.append("")
    lines += every_compensator("Validation set: every compensator", val["cases"])
    return lines
