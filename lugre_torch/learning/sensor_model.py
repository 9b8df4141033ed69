"""The learner's model of the stage's velocity sensor (``region.nominal_sensor``).

The alpha-beta filter of ``physics.sensors`` is linear in the position, so
its velocity estimate of a motion is a linear filter of the mean velocity
over each sample; here it is written as two constant-coefficient recurrences
so that autograd goes through it.
"""
from __future__ import annotations

import torch

from .scan import constant_recurrence

Tensor = torch.Tensor


def alpha_beta_response(v_mean: Tensor, lam: float, method: str = "scan") -> Tensor:
    """The critically damped alpha-beta filter's velocity estimate as a linear filter of the motion.

    v_mean[k] = (x[k] - x[k-1]) / dt (zero at k = 0 and before: the filter
    starts at rest on x[0]). With the gains of ``alpha_beta_gains`` the
    filter's transfer function is V_hat / X = (beta / dt) z (z - 1) / (z - lam)^2,
    so v_hat = beta R(R(v_mean)), R the recurrence y[k] = lam y[k-1] + u[k]
    (two constant-coefficient recurrences, differentiable). Equals
    ``alpha_beta_filter`` on an unquantized position record (tests).
    """
    return (1.0 - lam) ** 2 * constant_recurrence(lam, constant_recurrence(lam, v_mean, method), method)
