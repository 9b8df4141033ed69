"""Paper-style Markdown tables from results.json (mm/s), with the paper's numbers beside ours."""
from __future__ import annotations

from ..physics.metrics import reduction
from .paper import PAPER

REGION_NAMES = {"start": "Motion start", "reversal_1": "1st reversal", "reversal_2": "2nd reversal",
                "reversal": "Reversal"}


def _row(label, paper, comp, index):
    """One row: the paper's numbers, ours, and the MBNN against the oracle without and with the input lead."""
    ours_none, ours_mbnn = comp["none"][index], comp["mbnn"][index]
    red = reduction(ours_none, ours_mbnn)
    ok = "yes" if red >= paper[2] else "no"
    cells = [f"{label}", f"{paper[0]:.2f}", f"{paper[1]:.2f}", f"{paper[2]:.2f}", f"{ours_none:.2f}", f"{ours_mbnn:.2f}",
             f"{red:.2f}", ok]
    for name in ("oracle", "oracle_lead"):
        ref = comp.get(name, {}).get(index)
        cells += ["-", "-"] if ref is None else [f"{ref:.2f}", f"{ours_mbnn / ref if ref > 0 else float('nan'):.2f}"]
    return "| " + " | ".join(cells) + " |"


HEADER = ("| | paper: without (mm/s) | paper: with (mm/s) | paper: reduction % | ours: without (mm/s) | "
          "ours: MBNN (mm/s) | ours: reduction % | >= paper | oracle (mm/s) | MBNN / oracle | "
          "oracle, input lead (mm/s) | MBNN / oracle, input lead |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|---|")


def results_markdown(results: dict) -> str:
    cases = results["cases"]
    lines = ["# LuGre MBNN compensation: the paper's Tables 2-5", "",
             "Velocity tracking error indices (eqs 43-44) in mm/s. 'without' = no compensation, 'MBNN' = both "
             "networks blended (the default blend), 'oracle' = LuGre observer with the true plant's parameters on "
             "v_meas, 'oracle, input lead' = the same on v_meas advanced as the MBNN's input (model.input_lead).",
             f"Windows (s): {results.get('windows_s', {})}", ""]
    titles = [("table2_3", "emax", "Table 2: maximum tracking error, 40 sin(pi t) mm/s"),
              ("table2_3", "erms", "Table 3: RMS tracking error, 40 sin(pi t) mm/s")]
    for case, index, title in titles:
        if case not in cases:
            continue
        lines += [f"## {title}", "", HEADER]
        for region, comp in cases[case]["regions"].items():
            lines.append(_row(REGION_NAMES.get(region, region), PAPER[case][region][index], comp, index))
        lines.append("")
    for case, title in (("table4", "Table 4: 40 sin(0.4 pi t) mm/s, motion start"),
                        ("table5", "Table 5: 70 sin(2 pi t) mm/s, reversal")):
        if case not in cases:
            continue
        lines += [f"## {title}", "", HEADER]
        for region, comp in cases[case]["regions"].items():
            for index, label in (("emax", "E_max"), ("erms", "E_rms")):
                lines.append(_row(label, PAPER[case][region][index], comp, index))
        lines.append("")
    lines += ["## Every compensator", "",
              "| case | region | compensator | E_max (mm/s) | E_rms (mm/s) | E_max reduction % | E_rms reduction % |",
              "|---|---|---|---|---|---|---|"]
    for case, data in cases.items():
        for region, comp in data["regions"].items():
            for name, val in comp.items():
                lines.append(f"| {case} | {region} | {name} | {val['emax']:.3f} | {val['erms']:.3f} | "
                             f"{reduction(comp['none']['emax'], val['emax']):.1f} | "
                             f"{reduction(comp['none']['erms'], val['erms']):.1f} |")
    lines.append("")
    rob = results.get("robustness")
    if rob:
        lines += ["## Robustness (Table 2-3 case)", "",
                  "| variant | region | none E_max / E_rms | oracle | MBNN time blend | MBNN state blend |",
                  "|---|---|---|---|---|---|"]
        for variant, data in rob.items():
            if variant == "description":
                continue
            for region, comp in data["regions"].items():
                cells = [f"{comp[k]['emax']:.2f} / {comp[k]['erms']:.2f}" for k in ("none", "oracle", "mbnn_time",
                                                                                   "mbnn_state")]
                lines.append(f"| {variant} | {region} | " + " | ".join(cells) + " |")
        lines.append("")
        for variant, text in rob.get("description", {}).items():
            lines.append(f"- {variant}: {text}")
        lines.append("")
    return "\n".join(lines)
