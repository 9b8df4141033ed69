"""Re-identifying the LuGre parameters and the nominal plant on the records (``model.init='identified'``)."""
from __future__ import annotations

from dataclasses import replace

import torch

from ..physics.friction import bilinear_coefficients
from ..physics.params import LuGre, Stage
from ..physics.plant import NominalPlant
from .mbnn import lead_velocity, previous
from .objective import _coefficient_residuals
from .optim import LevenbergMarquardt
from .records import Records


def identify_lugre(nominal: Stage, rec: Records, T: float, stribeck: bool, iters: int = 20,
                   input_lead: float = 0.0, identify_plant: bool = False,
                   ripple: torch.Tensor | None = None, identify_sigma0: bool = True) -> tuple[Stage, dict]:
    """LuGre parameters of the analytic bilinear model (eqs 13-17) that minimize the cost (eq 25) on ``rec``.

    With the nets replaced by their analytic forms the cost is a least-squares problem in 3 parameters (Fc, sigma0,
    sigma1; 5 with Stribeck: also Fs - Fc and vs), solved by Levenberg-Marquardt over their log-ratios to the
    nominal values, the Jacobian by forward-mode autograd; the identified functions become the residual nets'
    prior (or the plain nets are fitted to them). Why: the real plant has drifted from Table 1 by tens of %, a
    long way for nets through a badly conditioned landscape (docs/design.md, init identified).

    With ``identify_plant`` the nominal plant's J and B are identified too (2 more log-ratios): the nets cannot
    represent an inertia error. Without ``identify_sigma0`` the bristle stiffness stays the nominal one (one
    log-ratio fewer): where the records do not resolve the pre-sliding range, sigma0 is not identifiable.

    With ``ripple`` (batch, N, n: the 'ripple' features sin, cos (2 pi j x / pitch) of ``mbnn.input_features`` on
    the records) an additive force Fc_nominal * sum_l a_l ripple_l is identified too (n more parameters, linear,
    started at 0): the a_l are the additive net's linear path on those features (``AdditiveNet``).

    Returns ``nominal`` with the identified friction (and J, B), and a report (the a_l as "identified_ripple").
    """
    from torch.func import jvp

    p0 = nominal.friction
    names = (["Fc"] + (["sigma0"] if identify_sigma0 else []) + ["sigma1"] + (["Fs", "vs"] if stribeck else [])
             + (["J", "B"] if identify_plant else []))
    n_log = len(names)  # the log-ratio parameters; the ripple's amplitudes follow, linear
    n_ripple = 0 if ripple is None else ripple.shape[-1]
    coefficient_residuals = _coefficient_residuals(nominal, rec, T, input_lead)
    v = lead_velocity(rec.v_meas, input_lead)  # the analytic model sees what the nets will see
    v_prev = previous(v)

    def params(q: torch.Tensor) -> tuple[LuGre, dict]:
        """LuGre with each parameter = nominal * exp(q_i); q has a leading dim (one row per direction)."""
        col = {n: q[:, i].reshape(-1, 1, 1) for i, n in enumerate(names)}
        Fc = p0.Fc * torch.exp(col["Fc"])
        Fs = Fc + (p0.Fs - p0.Fc) * torch.exp(col["Fs"]) if stribeck else Fc  # keeps Fs >= Fc
        vs = p0.vs * torch.exp(col["vs"]) if stribeck else torch.full_like(Fc, p0.vs)
        plant = {n: getattr(nominal, n) * torch.exp(col[n]) for n in ("J", "B")} if identify_plant else {}
        sigma0 = p0.sigma0 * torch.exp(col["sigma0"]) if identify_sigma0 else torch.full_like(Fc, p0.sigma0)
        return replace(p0, Fc=Fc, Fs=Fs, vs=vs, sigma0=sigma0, sigma1=p0.sigma1 * torch.exp(col["sigma1"])), plant

    def additive(q: torch.Tensor) -> torch.Tensor | None:
        """Fc_nominal * sum_l a_l ripple_l (k, batch, N), N; None without the ripple."""
        if ripple is None:
            return None
        return p0.Fc * torch.einsum("kl,bnl->kbn", q[:, n_log:], ripple)

    def residuals(q: torch.Tensor) -> torch.Tensor:
        p, plant = params(q)
        nominal_plant = NominalPlant(plant["J"], plant["B"], T) if plant else None
        return coefficient_residuals(*bilinear_coefficients(v, v_prev, T, p, stribeck), p.sigma1, nominal_plant,
                                     additive=additive(q))

    k = n_log + n_ripple
    q = torch.nn.Parameter(torch.zeros(k, dtype=torch.float64, device=v.device))

    def residual_jacobian_fn():
        primal = q.detach().unsqueeze(0).expand(k, k).contiguous()
        r, jt = jvp(residuals, (primal,), (torch.eye(k, dtype=q.dtype, device=q.device),))
        return r[0], jt.T

    def cost_fn():
        with torch.no_grad():
            return 0.5 * residuals(q.detach().unsqueeze(0)).pow(2).mean()

    before = float(cost_fn())
    opt = LevenbergMarquardt([q])
    for _ in range(iters):
        e0, e1 = opt.step(residual_jacobian_fn, cost_fn)
        if e1 >= e0 * (1 - 1e-6):  # converged (or no further step accepted)
            break
    with torch.no_grad():
        p, plant = params(q.detach().unsqueeze(0))
    one = lambda x: float(x.reshape(-1)[0])  # noqa: E731
    friction = replace(p0, **{n: one(getattr(p, n)) for n in ("Fc", "Fs", "vs", "sigma0", "sigma1")})
    identified = replace(nominal, friction=friction, **{n: one(x) for n, x in plant.items()})
    report = {"cost_nominal_params": before, "cost_identified_params": float(cost_fn()),
              "identified": {n: getattr(friction, n) for n in names if n not in plant}}
    if identify_plant:
        report["identified_plant"] = {"J": identified.J, "B": identified.B}
    if n_ripple:
        report["identified_ripple"] = [float(a) for a in q.detach()[n_log:]]
    return identified, report
