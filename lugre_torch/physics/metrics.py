"""Tracking-error indices of the paper (eqs 43-44), per region window, in mm/s."""
from __future__ import annotations

import numpy as np

MM = 1e3  # mm per m


def window_mask(t: np.ndarray, window: tuple[float, float]) -> np.ndarray:
    lo, hi = window
    return (t >= lo) & (t < hi)


def emax(v_ref: np.ndarray, v: np.ndarray) -> float:
    """Eq 43: max |v_ref - v| (the paper writes x for the velocity), mm/s."""
    return float(np.max(np.abs(v_ref - v)) * MM)


def erms(v_ref: np.ndarray, v: np.ndarray) -> float:
    """Eq 44: sqrt(mean((v_ref - v)^2)), mm/s."""
    return float(np.sqrt(np.mean((v_ref - v) ** 2)) * MM)


def indices(t, v_ref, v, window) -> dict[str, float]:
    m = window_mask(t, window)
    return {"emax": emax(v_ref[m], v[m]), "erms": erms(v_ref[m], v[m])}


def reduction(without: float, with_: float) -> float:
    """(E1 - E2) / E1 in %, as in Tables 2-5."""
    return 100.0 * (without - with_) / without if without > 0 else float("nan")


def t_quantile(dof: int) -> float:
    """The 97.5 % quantile of Student's t with ``dof`` degrees of freedom (scipy.stats.t)."""
    from scipy import stats

    return float(stats.t.ppf(0.975, dof))


def mean_ci95(values) -> tuple[float, float]:
    """(mean, half-width of the 95 % t-interval of the mean) of independent draws: t_{0.975, n-1} s / sqrt(n).

    One value: half-width NaN (no spread is known); non-finite values propagate.
    """
    x = np.asarray(values, dtype=np.float64).ravel()
    if x.size == 0:
        return float("nan"), float("nan")
    m = float(x.mean())
    if x.size == 1:
        return m, float("nan")
    return m, float(t_quantile(x.size - 1) * x.std(ddof=1) / np.sqrt(x.size))


def phase_cell(per_phase: list[dict[str, float]]) -> dict[str, object]:
    """A figure over K encoder phases: for emax and erms (mm/s) the phase mean, ``<k>_ci95`` (the 95 % half-width)
    and ``<k>_phases`` (the K values)."""
    out: dict[str, object] = {}
    for k in ("emax", "erms"):
        vals = [float(p[k]) for p in per_phase]
        out[k], out[f"{k}_ci95"] = mean_ci95(vals)
        out[f"{k}_phases"] = vals
    return out


def paired(a, b, op: str = "diff") -> tuple[float, float]:
    """A comparison of two figures measured at the same phases, paired phase by phase, with its 95 % interval:
    op 'diff': a_i - b_i; 'ratio': a_i / b_i; 'reduction': 100 (b_i - a_i) / b_i (% of b, Tables 2-5's
    reduction of a against b). Returns (mean, half-width)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if op == "diff":
        d = a - b
    elif op == "ratio":
        d = a / b
    elif op == "reduction":
        d = 100.0 * (b - a) / b
    else:
        raise ValueError(f"paired: op must be one of diff, ratio, reduction (got {op!r})")
    return mean_ci95(d)
