"""Figures of a recorded log (matplotlib, Agg): the training windows, measured against simulated signals,
friction-velocity maps. Velocities in mm/s, positions in mm, forces in N."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..files import save_figure  # noqa: E402
from ..learning.data import WindowRule, event_times  # noqa: E402
from .plots import LEGEND_ROOM, legend_below, legend_right  # noqa: E402

MM = 1e3
MAP_PERCENTILES = (0.5, 99.5)  # friction_map.png's axes span these percentiles of its points (outliers off it)


def robust_limits(*arrays, percentiles=MAP_PERCENTILES, margin: float = 0.05) -> tuple[float, float]:
    """(low, high) axis limits spanning the ``percentiles`` of the finite values of ``arrays`` together, widened by
    ``margin`` of the span each side: a few outlying points (a spike of the inverse model's acceleration) do not
    set the scale; they lie off the axes."""
    x = np.concatenate([np.ravel(np.asarray(a, dtype=float)) for a in arrays])
    x = x[np.isfinite(x)]
    if x.size == 0:
        return -1.0, 1.0
    lo, hi = np.percentile(x, percentiles)
    pad = margin * (hi - lo) if hi > lo else max(abs(hi), 1.0) * margin
    return float(lo - pad), float(hi + pad)


def plot_windows(prep, region: str, path: Path) -> None:
    """The log's learner velocity with the training / validation windows shaded and the held-out span."""
    log = prep.log
    L = prep.train.u.shape[1] - int(prep.train.start[0])  # the cost part of a window (after its warm-up)
    fig, ax = plt.subplots(figsize=(12, 3.5))
    ax.plot(log.t, log.v * MM, "k", lw=0.7, label="velocity (zero-phase estimate)")
    for starts, color, name in ((prep.train_windows.starts, "tab:blue", "training windows"),
                                (prep.validation_windows.starts, "tab:orange", "validation windows")):
        for i, s in enumerate(starts):
            ax.axvspan(log.t[s], log.t[min(s + L, log.n) - 1], color=color, alpha=0.25, label=name if i == 0 else None)
    k1 = prep.train_span[1]
    if k1 < log.n:
        ax.axvspan(log.t[k1], log.t[-1], color="0.6", alpha=0.3, label="held-out span")
    if region in ("start", "reverse"):
        for i, te in enumerate(event_times(log, region, WindowRule())):
            ax.axvline(te, color="tab:red", lw=0.8, ls="--", label=f"located {region} events" if i == 0 else None)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("velocity (mm/s)")
    ax.set_title(f"{Path(log.path).name}: region '{region}'")
    legend_right(ax)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def plot_simulations(t, measured: dict, simulated: dict, path: Path, title: str = "") -> None:
    """measured: {force, velocity, position}; simulated: {model: {force, velocity, position}}; the last row
    is each model's force error (simulated - measured), where the models differ visibly."""
    rows = (("force", "force (N)", 1.0), ("velocity", "velocity (mm/s)", MM), ("position", "position (mm)", MM))
    fig, ax = plt.subplots(4, 1, figsize=(12, 10), sharex=True)
    for a, (key, label, scale) in zip(ax, rows):
        a.plot(t, measured[key] * scale, "k", lw=1.2, label="measured")
        for name, sim in simulated.items():
            a.plot(t, sim[key] * scale, lw=0.8, label=name)
        a.set_ylabel(label)
        a.grid(alpha=0.3)
    for name, sim in simulated.items():
        ax[3].plot(t, sim["force"] - measured["force"], lw=0.7, label=name)
    ax[3].set_ylabel("force error (N)")
    ax[3].grid(alpha=0.3)
    legend_right(ax[3])
    legend_right(ax[0])
    ax[-1].set_xlabel("time (s)")
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def plot_friction_maps(v: np.ndarray, inverse: np.ndarray, models: dict, path: Path, title: str = "") -> None:
    """Each model's friction against the velocity, over the inverse-model points (force - J a - B v - offset).

    The axes span the ``MAP_PERCENTILES`` of the points (``robust_limits``), so a few outliers do not squeeze the
    map into a line; one legend below the panels (each panel's title names its model).
    """
    fig, axes = plt.subplots(1, len(models), figsize=(4.5 * len(models), 4.5), sharey=True, squeeze=False)
    for a, (name, f) in zip(axes[0], models.items()):
        a.plot(v * MM, inverse, ".", ms=1, color="0.7", label="inverse model (measured)")
        a.plot(v * MM, f, ".", ms=1, color="tab:blue", label="the panel's model")
        a.set_title(name)
        a.set_xlabel("velocity (mm/s)")
        a.grid(alpha=0.3)
    axes[0][0].set_xlim(*robust_limits(v * MM))
    axes[0][0].set_ylim(*robust_limits(inverse, *models.values()))
    for a in axes[0][1:]:
        a.set_xlim(axes[0][0].get_xlim())
    axes[0][0].set_ylabel("friction (N)")
    legend_below(fig, axes[0][0], ncol=2, markerscale=8)
    fig.suptitle(title)
    fig.tight_layout(rect=(0, LEGEND_ROOM, 1, 1))
    save_figure(fig, path, dpi=120)
    plt.close(fig)
