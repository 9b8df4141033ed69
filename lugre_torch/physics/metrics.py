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
