"""Sensing: linear-encoder quantization, measurement noise and the alpha-beta filter.

Controllers and compensators only ever see these measured signals. The
closed-loop kernel (``_kernels.closed_loop``) runs the same arithmetic; the
functions here are its batched torch reference.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..errors import require
from .params import _finite

Tensor = torch.Tensor


@dataclass
class Sensors:
    """Encoder and velocity estimation of the stage.

    quantization: encoder counts x_meas = BLU floor((x + offset) / BLU) - offset; the paper's
    coarse and fine basic length units are 0.0791 um and 0.020 um. ``position_offset`` shifts the
    count grid against the scale (the encoder's phase; 0 to 1 BLU covers every phase) without biasing
    the reading: it shows which digits of a table a one-count change moves.
    estimator: "alpha_beta" (the paper's) or "true" (the exact velocity, for
    studies that remove the sensor). The alpha-beta gains come from a
    critically damped tracking bandwidth (see ``alpha_beta_gains``).
    Noise is Gaussian, independent per sample, seeded by ``seed``.
    """

    quantization: bool = True
    blu: float = 0.0791e-6  # m
    estimator: str = "alpha_beta"
    filter_bandwidth_hz: float = 500.0
    position_offset: float = 0.0  # m, the count grid's phase against the scale (see above)
    position_noise_std: float = 0.0  # m, added before quantization
    velocity_noise_std: float = 0.0  # m/s, added to the velocity estimate
    seed: int = 0

    def validate(self, path: str = "sensors") -> "Sensors":
        _finite(path, self)
        require(self.blu > 0, f"{path}.blu", "> 0", self.blu)
        require(self.estimator in ("alpha_beta", "true"), f"{path}.estimator", "one of 'alpha_beta', 'true'",
                self.estimator)
        require(self.filter_bandwidth_hz > 0, f"{path}.filter_bandwidth_hz", "> 0", self.filter_bandwidth_hz)
        require(self.position_noise_std >= 0, f"{path}.position_noise_std", ">= 0", self.position_noise_std)
        require(self.velocity_noise_std >= 0, f"{path}.velocity_noise_std", ">= 0", self.velocity_noise_std)
        require(isinstance(self.seed, int) and self.seed >= 0, f"{path}.seed", "an integer >= 0", self.seed)
        return self


def alpha_beta_gains(bandwidth_hz: float, dt: float) -> tuple[float, float]:
    """Critically damped alpha-beta gains (Kalata): both error poles at lambda = exp(-w dt).

    The filter's error dynamics z^2 - (2 - alpha - beta) z + (1 - alpha) then
    equal (z - lambda)^2: alpha = 1 - lambda^2, beta = (1 - lambda)^2.
    """
    lam = alpha_beta_pole(bandwidth_hz, dt)
    return 1.0 - lam * lam, (1.0 - lam) ** 2


def alpha_beta_pole(bandwidth_hz: float, dt: float) -> float:
    """lambda = exp(-w dt), the double pole of the critically damped filter (``alpha_beta_gains``)."""
    require(bandwidth_hz > 0, "filter_bandwidth_hz", "> 0", bandwidth_hz)
    return math.exp(-2.0 * math.pi * bandwidth_hz * dt)


def quantize(x: Tensor, blu: float, offset: float = 0.0) -> Tensor:
    """Encoder reading: the count below x + offset, times the basic length unit, less the offset."""
    return blu * torch.floor((x + offset) / blu) - offset


def alpha_beta_filter(x_meas: Tensor, dt: float, alpha: float, beta: float) -> tuple[Tensor, Tensor]:
    """Run the alpha-beta filter over (..., N) position readings; returns (x_hat, v_hat).

    x_p = x_hat + dt v_hat; r = x_meas - x_p; x_hat = x_p + alpha r;
    v_hat += beta r / dt. Starts at x_hat = x_meas[0], v_hat = 0.
    """
    xh, vh = x_meas[..., 0], torch.zeros_like(x_meas[..., 0])
    xs, vs = [xh], [vh]
    for k in range(1, x_meas.shape[-1]):
        xp = xh + dt * vh
        res = x_meas[..., k] - xp
        xh = xp + alpha * res
        vh = vh + beta / dt * res
        xs.append(xh), vs.append(vh)
    return torch.stack(xs, -1), torch.stack(vs, -1)
