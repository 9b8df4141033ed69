"""Paper-style figures (matplotlib, Agg backend; velocities in mm/s, forces in N)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..files import save_figure  # noqa: E402

MM = 1e3  # mm per m


def legend_right(ax, **kwargs):
    """The axes' legend beside it, right of the plotting area (never over the data); ``tight_layout`` makes room."""
    return ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8, **kwargs)


def legend_below(fig, ax, ncol: int = 3, **kwargs):
    """One legend for the figure (``ax``'s entries) below every panel, for grids where a panel's right is another
    panel; call ``fig.tight_layout(rect=(0, LEGEND_ROOM, 1, 1))`` after it."""
    handles, labels = ax.get_legend_handles_labels()
    return fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8, frameon=True, **kwargs)


LEGEND_ROOM = 0.09  # the figure's bottom fraction legend_below takes


def plot_trajectory(res, path: Path, title: str = "", row: int = 0, phases: bool = False) -> None:
    """Reference and response, tracking error, and friction of one closed-loop run; with ``phases`` the tracking
    errors of every other row (the other encoder phases) faintly behind the row's."""
    t = res.t
    fig, ax = plt.subplots(3, 1, figsize=(10, 7.5), sharex=True)
    ax[0].plot(t, res.v_ref[row] * MM, "k:", label="command")
    ax[0].plot(t, res.v[row] * MM, label="velocity")
    ax[0].plot(t, res.v_meas[row] * MM, lw=0.7, alpha=0.7, label="measured (alpha-beta)")
    ax[0].set_ylabel("velocity (mm/s)")
    legend_right(ax[0])
    line, = ax[1].plot(t, (res.v_ref[row] - res.v[row]) * MM, label="encoder phase 0")
    if phases and res.v.shape[0] > 1:
        for r in range(res.v.shape[0]):
            if r != row:
                ax[1].plot(t, (res.v_ref[r] - res.v[r]) * MM, lw=0.6, alpha=0.25, color=line.get_color())
        ax[1].plot([], [], lw=0.6, alpha=0.4, color=line.get_color(), label=f"the other {res.v.shape[0] - 1} phases")
        legend_right(ax[1])
    ax[1].set_ylabel("tracking error (mm/s)")
    ax[2].plot(t, res.friction[row], label="LuGre friction")
    if np.any(res.compensation[row]):
        ax[2].plot(t, res.compensation[row], "--", label="compensation")
    ax[2].set_ylabel("force (N)")
    ax[2].set_xlabel("time (s)")
    legend_right(ax[2])
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def plot_cost(history: dict, threshold: float | None, path: Path, title: str = "",
              recorded: bool | None = None) -> None:
    """Cost against epoch (the paper's Figs 8 and 10), log scale, with the second set's cost dashed.

    ``recorded``: the run learned from a recorded log (None: a run with a validation score, ``history["select"]``,
    which ``fit`` keeps only on a log). Then the second set is the validation part of the log's training span
    (labelled so; the held-out span is never scored in training) and the stop threshold, the paper's value for the
    simulated plant, is not drawn; on simulated records it is the held-out commands' cost and the threshold is
    drawn (``threshold`` None: not drawn either way).
    """
    recorded = "select" in history if recorded is None else recorded
    fig, ax = plt.subplots(figsize=(8, 4))
    ep = np.arange(1, len(history["cost"]) + 1)
    if "initial_cost" in history:
        ep, cost = np.r_[0, ep], np.r_[history["initial_cost"], history["cost"]]
        held = np.r_[np.nan, history["heldout_cost"]]
    else:
        cost, held = np.asarray(history["cost"]), np.asarray(history["heldout_cost"])
    ax.semilogy(ep, cost, label="training E")
    ax.semilogy(ep, held, "--", label="validation E" if recorded else "held-out E")
    if threshold is not None and not recorded:
        ax.axhline(threshold, color="k", ls=":", label=f"threshold {threshold:g}")
    ax.set_xlabel("epoch")
    ax.set_ylabel("E ((mm/s)$^2$)")
    ax.grid(alpha=0.3, which="both")
    legend_right(ax)
    ax.set_title(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def plot_friction_estimate(rec, f_hat, dt: float, path: Path, row: int = 0, recorded: bool | None = None):
    """Estimated against true friction on a held-out command; returns the figure (for TensorBoard).

    ``recorded``: the records are windows of a log (None: records whose ``v`` is their ``v_meas``, as a log's are,
    having no true velocity): then the other curve is the inverse model's friction of the validation window.
    """
    recorded = bool(torch_equal(rec.v, rec.v_meas)) if recorded is None else recorded
    f_true = rec.friction[row].cpu().numpy()
    est = f_hat[row].detach().cpu().numpy()
    t = np.arange(len(f_true)) * dt
    fig, ax = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    ax[0].plot(t, rec.v_meas[row].cpu().numpy() * MM, label="measured velocity")
    ax[0].set_ylabel("velocity (mm/s)")
    label = rec.labels[row] if rec.labels else ""
    ax[0].set_title(f"validation window {label}" if recorded else label)
    ax[1].plot(t, f_true, label="inverse model (measured)" if recorded else "true friction")
    ax[1].plot(t, est, "--", label="MBNN estimate")
    ax[1].set_ylabel("force (N)")
    ax[1].set_xlabel("time (s)")
    legend_right(ax[1])
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    return fig


def torch_equal(a, b) -> bool:
    """Whether two tensors are the same values (the same object included)."""
    return a is b or (a.shape == b.shape and bool((a == b).all()))


def _zoom(ax, t, run, names, labels, window, styles):
    """Velocity against the command in ``window``: each compensator's first encoder phase drawn, its other phases
    faintly in the same colour (the spread the phase means average over)."""
    res = run.res
    m = (t >= window[0]) & (t < window[1])
    ax.plot(t[m], res.v_ref[run.row(names[0])][m] * MM, "k:", label="command")
    for name, lab, st in zip(names, labels, styles):
        rows = list(run.rows(name))
        line, = ax.plot(t[m], res.v[rows[0]][m] * MM, ls=st, label=lab)
        for r in rows[1:]:
            ax.plot(t[m], res.v[r][m] * MM, ls="-", lw=0.6, alpha=0.25, color=line.get_color())
    ax.set_xlabel("time (s)")
    ax.set_ylabel("velocity (mm/s)")
    ax.grid(alpha=0.3)


def compensation_figures(runs: dict, cases: dict, out: Path) -> None:
    """fig11.png (40 sin(pi t): all and zooms), fig12.png (estimated vs true friction), fig13.png, fig14.png."""
    show = [("none", "without compensation", "--"), ("mbnn", "MBNN", "-"), ("oracle", "oracle", "-."),
            ("identified_lugre", "identified LuGre (the MBNN's prior)", ":"),
            ("true_friction", "true friction fed forward", (0, (1, 3)))]
    if runs:
        present = set(next(iter(runs.values())).names)
        show = [s for s in show if s[0] in present]
    names = [s[0] for s in show]
    if "table2_3" in runs:
        run = runs["table2_3"]
        cmd, res = run.cmd, run.res
        labels, styles = [s[1] for s in show], [s[2] for s in show]
        regions = list(cases["table2_3"].regions.items())
        fig, axes = plt.subplots(2, 2, figsize=(11, 8))
        axes = axes.ravel()
        _zoom(axes[0], res.t, run, names, labels, (0, res.t[-1] + 1), styles)
        axes[0].set_title("(a) " + cmd.label)
        legend_below(fig, axes[0])
        for ax, (region, win), tag in zip(axes[1:], regions, "bcd"):
            _zoom(ax, res.t, run, names, labels, win, styles)
            ax.set_title(f"({tag}) {region}")
        fig.tight_layout(rect=(0, LEGEND_ROOM, 1, 1))
        save_figure(fig, out / "fig11.png", dpi=120)
        plt.close(fig)
        i = run.row("mbnn")
        fig, ax = plt.subplots(figsize=(10, 4))
        ax.plot(res.t, res.friction[i], label="true friction (plant)")
        ax.plot(res.t, res.compensation[i], "--", label="MBNN estimate T_fn")
        ax.plot(res.t, res.compensation[run.row("oracle")], ":", label="oracle estimate")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("force (N)")
        ax.grid(alpha=0.3)
        legend_right(ax)
        ax.set_title("Fig. 12: estimated friction, " + cmd.label)
        fig.tight_layout()
        save_figure(fig, out / "fig12.png", dpi=120)
        plt.close(fig)
    for case, fname, title in (("table4", "fig13.png", "Fig. 13"), ("table5", "fig14.png", "Fig. 14")):
        if case not in runs:
            continue
        run = runs[case]
        cmd, res = run.cmd, run.res
        win = list(cases[case].regions.values())[0]
        fig, ax = plt.subplots(figsize=(9.5, 4.5))
        _zoom(ax, res.t, run, names, [s[1] for s in show], win, [s[2] for s in show])
        ax.set_title(f"{title}: {cmd.label}")
        legend_right(ax)
        fig.tight_layout()
        save_figure(fig, out / fname, dpi=120)
        plt.close(fig)
