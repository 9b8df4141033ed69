"""The compiled loop's vectors, declared once: each vector's fields in order, their offsets and the vector's size.

The numba kernels (``_kernels``) take float64 vectors instead of long argument lists; everything that builds or
reads such a vector (``plant.plant_vector``, ``loop.Loop.controller_vector``, ``loop.Compensator.row``, the
MBNN's prior and extra-input spec, ``integrate.IntegratorConfig.vector``, the exported C and ONNX step, the tests'
torch reference) takes the offsets from here. Each ``Layout`` below publishes, as module constants,
``<PREFIX>_<FIELD>`` (the field's first offset) and ``N_<VECTOR>`` (the size); a kernel reads them as
compile-time constants. Adding a parameter is one line in its layout plus its use.

Vectors (units SI):
- ``PLANT`` (P_*): the stage (eq 1, Table 1) and its LuGre friction (eqs 2-6 with exponent delta), the Stribeck
  switch (mode 0 always, 1 the paper's; exit and standstill velocity, re-arm time), then ``params.Effects`` (all
  neutral by default, so the plant is plain LuGre bit for bit): Coulomb variation along the guide and its
  wavelength, the negative direction's Coulomb and static factors, the drift rate (1/s), the ripple's pitch,
  ``N_RIPPLE`` ripple amplitudes (N) and as many phases (rad).
- ``COMPENSATOR`` (Q_*): a compensator row is a plant vector (the friction model of the static and observer
  kinds) followed by the blend: t1, t2 of eqs 39-40, the state blend's exit and standstill velocity, re-arm and
  blend time, the clip on the estimate (N, 0: none), the observer's input lead (samples).
- ``CONTROLLER`` (C_*): PI gains, position-loop gain (1/s), feedforward J and B, force limit (N, 0: none),
  alpha-beta gains, estimator flag (1: alpha-beta, 0: the true velocity), encoder count (m, 0: no quantization).
- ``PRIOR`` (R_*): the analytic LuGre a residual MBNN corrects (Fs, Fc, vs, sigma0, sigma1, delta, Stribeck flag,
  on flag, sample time T), the speed up to which the nets' correction holds (m/s; 0: at every speed), past
  which it fades to that prior (``correction_weight``), and the rest speed (m/s; 0: none) below which the
  varphi net's correction is off, so the bristle state holds at rest (``rest_weight``).
- ``EXTRA`` (X_*): a model's extra inputs (model.inputs): the feature count, flags for direction, ripple and
  position, and their constants (velocity epsilon m/s, ripple harmonics, pitch m, position scale m).
- ``INTEGRATOR`` (I_*): the plant's integration (``physics.integrate``): method code, tolerance, sub-steps, step
  budget, then the step controller's constants (passed at run time: a compiled kernel's cache does not see
  another module's globals change).
"""
from __future__ import annotations

import numpy as np


class Layout:
    """A float64 vector of named fields, each ``size`` long, laid out in order from offset ``start``."""

    def __init__(self, name: str, prefix: str, fields: list[str | tuple[str, int]], start: int = 0):
        self.name, self.prefix, self.offsets, self.sizes = name, prefix, {}, {}
        at = start
        for f in fields:
            key, size = (f, 1) if isinstance(f, str) else f
            if key in self.offsets:
                raise ValueError(f"layout {name}: field {key!r} declared twice")
            self.offsets[key], self.sizes[key] = at, size
            at += size
        self.start, self.size = start, at

    def constants(self) -> dict[str, int]:
        """``<PREFIX>_<FIELD>``: the field's first offset; ``N_<NAME>``: the vector's size."""
        out = {f"{self.prefix}_{key}": off for key, off in self.offsets.items()}
        out[f"N_{self.name}"] = self.size
        return out

    def vector(self, base: np.ndarray | None = None, **values) -> np.ndarray:
        """A vector of ``size`` (a copy of ``base``, else zeros) with the named fields set (a field of size > 1
        takes a sequence, padded with zeros)."""
        out = np.zeros(self.size) if base is None else np.array(base, dtype=np.float64)
        for key, value in values.items():
            off, size = self.offsets[key], self.sizes[key]
            if size == 1:
                out[off] = value
            else:
                arr = np.asarray(value, dtype=np.float64).ravel()
                if arr.size > size:
                    raise ValueError(f"layout {self.name}: {key} holds at most {size} values (got {arr.size})")
                out[off:off + size] = 0.0
                out[off:off + arr.size] = arr
        return out


N_RIPPLE = 4  # harmonics of the force ripple
PLANT = Layout("PLANT", "P", ["J", "B", "FS", "FC", "VS", "S0", "S1", "S2", "DELTA",
                              "MODE", "VEXIT", "VSTILL", "REARM",
                              "CVAR", "CWAVE", "NEGC", "NEGS", "DRIFT", "PITCH",
                              ("RIPPLE", N_RIPPLE), ("RIPPLE_PHASE", N_RIPPLE)])
COMPENSATOR = Layout("COMP", "Q", ["T1", "T2", "VEXIT", "VSTILL", "REARM", "BLEND", "CLIP", "LEAD"], start=PLANT.size)
CONTROLLER = Layout("CTRL", "C", ["KP", "KI", "KX", "FFJ", "FFB", "UMAX", "ALPHA", "BETA", "ESTIMATOR", "BLU"])
PRIOR = Layout("PRIOR", "R", ["FS", "FC", "VS", "S0", "S1", "DELTA", "STRIBECK", "ON", "T", "SPAN", "REST"])
EXTRA = Layout("EXTRA", "X", ["COUNT", "DIRECTION", "RIPPLE", "POSITION", "VEPS", "HARMONICS", "PITCH", "XSCALE"])
INTEGRATOR = Layout("INTEG", "I", ["METHOD", "TOL", "SUBSTEPS", "MAXSTEPS", "ERRX", "ERRV", "SAFETY", "FACMIN",
                                   "FACMAX", "KI", "KP", "FLOOR", "ORDER", "HALVINGS", "DFACMAX", "ERRZ"])
LAYOUTS = (PLANT, COMPENSATOR, CONTROLLER, PRIOR, EXTRA, INTEGRATOR)

# the compensator kinds (Compensator.kind) and their codes in a batch row (closed_loop's ``kinds``)
COMPENSATOR_KINDS = {"none": 0, "coulomb": 1, "static": 2, "observer": 3, "mbnn_start": 4, "mbnn_reverse": 5,
                     "mbnn_time": 6, "mbnn_state": 7,
                     # the true plant's own friction at its true state, fed forward: not realizable
                     "true_friction": 8}
(COMP_NONE, COMP_COULOMB, COMP_STATIC, COMP_OBSERVER, COMP_MBNN_START, COMP_MBNN_REVERSE, COMP_MBNN_TIME,
 COMP_MBNN_STATE, COMP_TRUE) = COMPENSATOR_KINDS.values()
MBNN_KIND_CODES = (COMP_MBNN_START, COMP_MBNN_REVERSE, COMP_MBNN_TIME, COMP_MBNN_STATE)

for _layout in LAYOUTS:
    globals().update(_layout.constants())
del _layout
