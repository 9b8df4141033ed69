"""Paper-style figures (matplotlib, Agg backend; velocities in mm/s, forces in N)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..files import save_figure  # noqa: E402

MM = 1e3  # mm per m


def plot_trajectory(res, path: Path, title: str = "", row: int = 0, phases: bool = False) -> None:
    """Reference and response, tracking error, and friction of one closed-loop run; with ``phases`` the tracking
    errors of every other row (the other encoder phases) faintly behind the row's."""
    t = res.t
    fig, ax = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    ax[0].plot(t, res.v_ref[row] * MM, "k:", label="command")
    ax[0].plot(t, res.v[row] * MM, label="velocity")
    ax[0].plot(t, res.v_meas[row] * MM, lw=0.7, alpha=0.7, label="measured (alpha-beta)")
    ax[0].set_ylabel("velocity (mm/s)")
    ax[0].legend(loc="upper right", fontsize=8)
    line, = ax[1].plot(t, (res.v_ref[row] - res.v[row]) * MM, label="encoder phase 0")
    if phases and res.v.shape[0] > 1:
        for r in range(res.v.shape[0]):
            if r != row:
                ax[1].plot(t, (res.v_ref[r] - res.v[r]) * MM, lw=0.6, alpha=0.25, color=line.get_color())
        ax[1].plot([], [], lw=0.6, alpha=0.4, color=line.get_color(), label=f"the other {res.v.shape[0] - 1} phases")
        ax[1].legend(loc="upper right", fontsize=8)
    ax[1].set_ylabel("tracking error (mm/s)")
    ax[2].plot(t, res.friction[row], label="LuGre friction")
    if np.any(res.compensation[row]):
        ax[2].plot(t, res.compensation[row], "--", label="compensation")
    ax[2].set_ylabel("force (N)")
    ax[2].set_xlabel("time (s)")
    ax[2].legend(loc="upper right", fontsize=8)
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def plot_cost(history: dict, threshold: float, path: Path, title: str = "") -> None:
    """Cost against epoch (the paper's Figs 8 and 10), log scale."""
    fig, ax = plt.subplots(figsize=(6, 4))
    ep = np.arange(1, len(history["cost"]) + 1)
    if "initial_cost" in history:
        ep, cost = np.r_[0, ep], np.r_[history["initial_cost"], history["cost"]]
        held = np.r_[np.nan, history["heldout_cost"]]
    else:
        cost, held = np.asarray(history["cost"]), np.asarray(history["heldout_cost"])
    ax.semilogy(ep, cost, label="training E")
    ax.semilogy(ep, held, "--", label="held-out E")
    ax.axhline(threshold, color="k", ls=":", label=f"threshold {threshold:g}")
    ax.set_xlabel("epoch")
    ax.set_ylabel("E ((mm/s)$^2$)")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    ax.set_title(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def plot_friction_estimate(rec, f_hat, dt: float, path: Path, row: int = 0):
    """Estimated against true friction on a held-out command; returns the figure (for TensorBoard)."""
    f_true = rec.friction[row].cpu().numpy()
    est = f_hat[row].detach().cpu().numpy()
    t = np.arange(len(f_true)) * dt
    fig, ax = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    ax[0].plot(t, rec.v_meas[row].cpu().numpy() * MM, label="measured velocity")
    ax[0].set_ylabel("velocity (mm/s)")
    ax[0].set_title(rec.labels[row] if rec.labels else "")
    ax[1].plot(t, f_true, label="true friction")
    ax[1].plot(t, est, "--", label="MBNN estimate")
    ax[1].set_ylabel("force (N)")
    ax[1].set_xlabel("time (s)")
    ax[1].legend()
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    return fig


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
        fig, axes = plt.subplots(2, 2, figsize=(11, 7.5))
        axes = axes.ravel()
        _zoom(axes[0], res.t, run, names, labels, (0, res.t[-1] + 1), styles)
        axes[0].set_title("(a) " + cmd.label)
        axes[0].legend(fontsize=8)
        for ax, (region, win), tag in zip(axes[1:], regions, "bcd"):
            _zoom(ax, res.t, run, names, labels, win, styles)
            ax.set_title(f"({tag}) {region}")
        fig.tight_layout()
        save_figure(fig, out / "fig11.png", dpi=120)
        plt.close(fig)
        i = run.row("mbnn")
        fig, ax = plt.subplots(figsize=(8, 4))
        ax.plot(res.t, res.friction[i], label="true friction (plant)")
        ax.plot(res.t, res.compensation[i], "--", label="MBNN estimate T_fn")
        ax.plot(res.t, res.compensation[run.row("oracle")], ":", label="oracle estimate")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("force (N)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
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
        fig, ax = plt.subplots(figsize=(7, 4.5))
        _zoom(ax, res.t, run, names, [s[1] for s in show], win, [s[2] for s in show])
        ax.set_title(f"{title}: {cmd.label}")
        ax.legend(fontsize=8)
        fig.tight_layout()
        save_figure(fig, out / fname, dpi=120)
        plt.close(fig)
