"""Optimizers of the MBNN's weights (Hydra group ``optim``) and the torch device choice.

``lm`` (the default) is Levenberg-Marquardt on the residuals of eq 25 with the
Jacobian from forward-mode autograd; ``adam`` and ``sgd`` (the paper's eq 38,
w <- w - eta dE/dw) take the gradient of the cost by backprop-through-time.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import torch

from ..errors import require
from ..presets import load


class LevenbergMarquardt:
    """Levenberg-Marquardt on the sum of squared residuals, Jacobian from autograd.

    Why: phi z + sigma1 v is a difference of two ~500 N terms, so the cost is badly conditioned and first-order
    steps crawl (docs/design.md, the learner). lam adapts: /3 after a successful step, x4 after a rejected one
    (Marquardt's diagonal scaling).
    """

    def __init__(self, params, lam: float = 1e-2, ridge: Optional[float] = None, max_lam: Optional[float] = None):
        """``ridge``: None damps by lam diag(J^T J), its diagonal clamped to 1e-12 of its largest entry; a number
        damps by lam diag(J^T J) + ridge I instead (the ridge keeps columns without effect solvable). ``max_lam``:
        None tries ``max_tries`` times a step; a number tries while lam <= max_lam (the weights stay after)."""
        self.params = list(params)
        self.lam = lam
        self.ridge = ridge
        self.max_lam = max_lam

    def state_dict(self) -> dict:
        """Plain data (a checkpoint holds nothing else): the damping as a Python float."""
        return {"lam": float(self.lam)}

    def load_state_dict(self, state: dict) -> None:
        """The damping of ``state_dict``; ConfigError (``optimizer.lam: ...``) unless it is a finite number > 0."""
        lam = state.get("lam") if isinstance(state, dict) else None
        require(isinstance(lam, (int, float)) and not isinstance(lam, bool) and math.isfinite(lam) and lam > 0,
                "optimizer.lam", "a finite number > 0 (the Levenberg-Marquardt damping)", lam)
        self.lam = float(lam)

    def _flat(self) -> torch.Tensor:
        return torch.cat([p.detach().reshape(-1) for p in self.params])

    def _assign(self, flat: torch.Tensor) -> None:
        i = 0
        with torch.no_grad():
            for p in self.params:
                p.copy_(flat[i:i + p.numel()].reshape(p.shape))
                i += p.numel()

    def step(self, residual_jacobian_fn, cost_fn, max_tries: int = 30) -> tuple[float, float]:
        """One iteration: solve (J^T J + damping) d = -J^T r, take d when the cost falls (lam / 3), else lam x 4
        and again (see ``__init__`` for the damping and how long it tries); returns (cost before, cost after)."""
        r, J = residual_jacobian_fn()
        e0 = float(cost_fn())
        g = J.T @ r
        H = J.T @ J
        if self.ridge is None:
            d = torch.diagonal(H).clamp_min(1e-12 * float(torch.diagonal(H).max()) + 1e-300)
            damped = lambda: H + self.lam * torch.diag(d)
        else:
            eye = torch.eye(H.shape[0], dtype=H.dtype, device=H.device)
            damped = lambda: H + self.lam * torch.diag(torch.diagonal(H)) + self.ridge * eye
        x0 = self._flat()
        tries = 0
        while self.lam <= self.max_lam if self.max_lam is not None else tries < max_tries:
            tries += 1
            try:
                step = torch.linalg.solve(damped(), -g)
            except RuntimeError:  # singular even with damping: damp more
                self.lam *= 4.0
                continue
            self._assign(x0 + step)
            e1 = float(cost_fn())
            if math.isfinite(e1) and e1 < e0:
                self.lam = max(self.lam / 3.0, 1e-12)
                return e0, e1
            self.lam *= 4.0
        self._assign(x0)
        return e0, e0


# the settings each optimizer uses (the others stay null); their values: configs/optim/<name>.yaml
OPTIM_SETTINGS = {"lm": ("lm_lambda",), "adam": ("lr", "grad_clip"), "sgd": ("lr", "grad_clip")}


@dataclass
class OptimConfig:
    """Optimizer (Hydra group ``optim``): 'lm' (default), 'adam', or 'sgd' (the paper's eq 38).

    The presets' values live in ``configs/optim/<name>.yaml``: ``OptimConfig.preset("adam")`` is ``optim=adam``.
    The settings are None here; ``validate`` names one its optimizer uses that is missing (``OPTIM_SETTINGS``).
    """

    name: str = "lm"
    lr: Optional[float] = None  # adam / sgd: learning rate (eta of eq 38)
    lm_lambda: Optional[float] = None  # lm: initial damping
    grad_clip: Optional[float] = None  # adam / sgd: clip the gradient norm (0 = off)

    @classmethod
    def preset(cls, name: str, **changes) -> "OptimConfig":
        """``configs/optim/<name>.yaml`` with ``changes`` (field values) on top, as ``optim=<name>`` composes it."""
        return load(cls, "optim", name, changes)

    def validate(self, path: str = "optim") -> "OptimConfig":
        require(self.name in OPTIM_SETTINGS, f"{path}.name", "one of " + ", ".join(map(repr, OPTIM_SETTINGS)),
                self.name)
        for key in ("lr", "lm_lambda", "grad_clip"):
            value, used = getattr(self, key), key in OPTIM_SETTINGS[self.name]
            if not used:
                require(value is None, f"{path}.{key}", f"null for optim '{self.name}' (it does not use it)", value)
                continue
            require(value is not None, f"{path}.{key}",
                    f"given for optim '{self.name}' (a preset sets it: OptimConfig.preset({self.name!r}), "
                    f"configs/optim/{self.name}.yaml)")
            low = 0.0 if key == "grad_clip" else None
            require(math.isfinite(value) and (value >= 0 if low == 0.0 else value > 0),
                    f"{path}.{key}", ">= 0" if low == 0.0 else "> 0", value)
        return self


def resolve_device(name: str) -> torch.device:
    require(name in ("cpu", "cuda", "auto"), "device", "one of 'cpu', 'cuda', 'auto'", name)
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda":
        require(torch.cuda.is_available(), "device", "'cpu' or 'auto' (no CUDA device is available)", name)
    return torch.device(name)
