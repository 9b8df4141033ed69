"""Paper-style Markdown tables from results.json (mm/s), with the paper's numbers beside ours."""
from __future__ import annotations

from ..physics.metrics import reduction
from .paper import PAPER

REGION_NAMES = {"start": "Motion start", "reversal_1": "1st reversal", "reversal_2": "2nd reversal",
                "reversal": "Reversal"}
# the columns beside the MBNN in the paper-style tables: (compensator, header), shown when the results hold it
REFERENCES = (("oracle", "oracle"), ("oracle_lead", "oracle, input lead"), ("identified_lugre", "identified LuGre"),
              ("mbnn_inputs", "MBNN with model.inputs"), ("true_friction", "true friction"))


def _fmt_pct(x) -> str:
    return "-" if x is None else f"{100 * x:.1f}"


def _row(label, paper, comp, index, refs, phase):
    """One row: the paper's numbers, ours, the MBNN against the references, and the MBNN's encoder-phase change."""
    ours_none, ours_mbnn = comp["none"][index], comp["mbnn"][index]
    red = reduction(ours_none, ours_mbnn)
    ok = "yes" if red >= paper[2] else "no"
    cells = [f"{label}", f"{paper[0]:.2f}", f"{paper[1]:.2f}", f"{paper[2]:.2f}", f"{ours_none:.2f}", f"{ours_mbnn:.2f}",
             f"{red:.2f}", ok]
    for name in refs:
        ref = comp.get(name, {}).get(index)
        cells += ["-", "-"] if ref is None else [f"{ref:.2f}", f"{ours_mbnn / ref if ref > 0 else float('nan'):.2f}"]
    cells.append(_fmt_pct(None if phase is None else phase.get("mbnn", {}).get(index)))
    return "| " + " | ".join(cells) + " |"


def _header(refs) -> str:
    head = ["", "paper: without (mm/s)", "paper: with (mm/s)", "paper: reduction %", "ours: without (mm/s)",
            "ours: MBNN (mm/s)", "ours: reduction %", ">= paper"]
    for name in refs:
        label = dict(REFERENCES)[name]
        head += [f"{label} (mm/s)", f"MBNN / {label}"]
    head.append("MBNN: encoder phase, max change %")
    return "| " + " | ".join(head) + " |\n|" + "---|" * len(head)


def _present(cases: dict) -> list[str]:
    """The reference compensators that the results hold (in REFERENCES order)."""
    names = {name for data in cases.values() for comp in data["regions"].values() for name in comp}
    return [name for name, _ in REFERENCES if name in names]


def results_markdown(results: dict) -> str:
    cases = results["cases"]
    refs = _present(cases)
    phase = results.get("phase_sensitivity")
    plant = results.get("plant", "")
    about = (f"Plant: `{plant}` (simulated: {results.get('plant_simulated', '')}). Velocity tracking error indices "
             "(eqs 43-44) in mm/s. 'without' = no compensation, 'MBNN' = both networks blended (the default blend), "
             "'oracle' = LuGre observer with the true plant's parameters on v_meas, 'oracle, input lead' = the same on "
             "v_meas advanced as the MBNN's input (model.input_lead), 'identified LuGre' = the MBNN's prior alone (the "
             "identified analytic LuGre in the MBNN's discretization), 'true friction' = the true plant's friction at "
             "its true state at each sample instant fed forward (not realizable).")
    if phase:
        about += (" 'encoder phase' = the largest relative change of the MBNN's figure when the encoder's count grid "
                  f"is shifted by {', '.join(f'{f:g}' for f in phase['offsets_blu'])} of one count "
                  "(sensors.position_offset).")
    lines = ["# LuGre MBNN compensation: the paper's Tables 2-5", "", about,
             f"Windows (s): {results.get('windows_s', {})}", ""]
    lines += selection_markdown(results)
    titles = [("table2_3", "emax", "Table 2: maximum tracking error, 40 sin(pi t) mm/s"),
              ("table2_3", "erms", "Table 3: RMS tracking error, 40 sin(pi t) mm/s")]
    phase_of = lambda case, region: None if phase is None else phase["cases"].get(case, {}).get(region)  # noqa: E731
    for case, index, title in titles:
        if case not in cases:
            continue
        lines += [f"## {title}", "", _header(refs)]
        for region, comp in cases[case]["regions"].items():
            lines.append(_row(REGION_NAMES.get(region, region), PAPER[case][region][index], comp, index, refs,
                              phase_of(case, region)))
        lines.append("")
    for case, title in (("table4", "Table 4: 40 sin(0.4 pi t) mm/s, motion start"),
                        ("table5", "Table 5: 70 sin(2 pi t) mm/s, reversal")):
        if case not in cases:
            continue
        lines += [f"## {title}", "", _header(refs)]
        for region, comp in cases[case]["regions"].items():
            for index, label in (("emax", "E_max"), ("erms", "E_rms")):
                lines.append(_row(label, PAPER[case][region][index], comp, index, refs, phase_of(case, region)))
        lines.append("")
    lines += every_compensator("Every compensator", cases, phase)
    if phase:
        lines += ["## Encoder phase sensitivity", "",
                  f"Largest relative change (%) of each compensator's figures over the Tables 2-5 regions when the "
                  f"count grid is shifted by {', '.join(f'{f:g}' for f in phase['offsets_blu'])} of one count "
                  f"({phase['blu_m'] * 1e6:g} um); a figure moves about this much from the encoder's phase alone "
                  f"({phase['wall_time_s']:.1f} s).", "",
                  "| compensator | E_max change % | E_rms change % |", "|---|---|---|"]
        for name, val in phase["max"].items():
            lines.append(f"| {name} | {_fmt_pct(val['emax'])} | {_fmt_pct(val['erms'])} |")
        lines.append("")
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
                cells = [f"{comp[k]['emax']:.2f} / {comp[k]['erms']:.2f}" for k in ("none", "oracle", "mbnn_time",
                                                                                   "mbnn_state")]
                lines.append(f"| {variant} | {region} | " + " | ".join(cells) + " |")
        lines.append("")
        for variant, text in rob.get("description", {}).items():
            lines.append(f"- {variant}: {text}")
        lines.append("")
    return "\n".join(lines)


def every_compensator(title: str, cases: dict, phase: dict | None = None) -> list[str]:
    """A row per case, region and compensator: E_max, E_rms, their reductions and (with ``phase``) the encoder
    phase change."""
    with_phase = phase is not None
    head = "| case | region | compensator | E_max (mm/s) | E_rms (mm/s) | E_max reduction % | E_rms reduction % |"
    rule = "|---|---|---|---|---|---|---|"
    if with_phase:
        head += " E_max phase change % | E_rms phase change % |"
        rule += "---|---|"
    lines = [f"## {title}", "", head, rule]
    for case, data in cases.items():
        for region, comp in data["regions"].items():
            for name, val in comp.items():
                row = (f"| {case} | {region} | {name} | {val['emax']:.3f} | {val['erms']:.3f} | "
                       f"{reduction(comp['none']['emax'], val['emax']):.1f} | "
                       f"{reduction(comp['none']['erms'], val['erms']):.1f} |")
                if with_phase:
                    ch = phase["cases"].get(case, {}).get(region, {}).get(name)
                    row += (f" {_fmt_pct(None if ch is None else ch['emax'])} | "
                            f"{_fmt_pct(None if ch is None else ch['erms'])} |")
                lines.append(row)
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
    for stage, rows in sel.get("scores", {}).items():
        if isinstance(rows, list) and rows:
            lines.append(f"- {stage}: " + "; ".join(f"{r['setting']}: {r['score']:.4f}" for r in rows))
    lines.append("")
    return lines


def validation_markdown(results: dict) -> list[str]:
    """The validation table (the chosen settings on the validation commands), apart from the test tables."""
    val = results.get("validation")
    if not val:
        return []
    lines = ["## Validation set (the commands the settings were chosen on; not Tables 2-5)", "",
             f"Score of each compensator ({val['score_rule']}; lower is better, 'none' = 1):", "",
             "| compensator | validation score | at each encoder phase " + str(val.get("offsets_blu", "")) + " |",
             "|---|---|---|"]
    for name, score in val["scores"].items():
        phases = ", ".join(f"{x:.4f}" for x in val.get("scores_by_phase", {}).get(name, []))
        lines.append(f"| {name} | {score:.4f} | {phases} |")
    lines.append("")
    lines += ["| case | command | regions (s) |", "|---|---|---|"]
    for case, data in val["cases"].items():
        lines.append(f"| {case} | {data['command']} | {val['windows_s'][case]} |")
    lines.append("")
    lines += every_compensator("Validation set: every compensator", val["cases"])
    return lines
