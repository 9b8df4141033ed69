"""The exported step: what the closed loop's MBNN compensator computes per sample, its arrays and its description.

Its backends: ``deploy.c99`` (dependency-free C99) and ``deploy.onnx_graph`` (an ONNX graph).

Both are generated from one weight layout, the kernel's ``MBNNArrays`` (``mbnn.pair_arrays``,
``LuGreMBNN.export``), and compute per sample what ``_kernels.closed_loop`` computes for the
compensator kinds mbnn_start, mbnn_reverse, mbnn_time and mbnn_state:

    v_i(k)    = v_meas(k) + lead (v_meas(k) - v_meas(k-1))        the nets' input (model.input_lead)
    v_i(k-1)  = v_meas(k-1) + lead (v_meas(k-1) - v_meas(k-2))    v_meas(-1) = v_meas(-2) = v_meas(0)
    theta, varphi, phi = nets (eqs 18-20, activation eq 41) [+ eqs 17, 16, 14 of the prior]
    varphi    = max(-1, varphi)                                   eq 16's lower bound
    z(k)   = varphi z(k-1) + theta (v_i(k) + v_i(k-1))            eq 15, m
    T_f(k) = phi z(k) + sigma1 v_i(k)                             eqs 13/24, N
    a non-finite z or T_f restarts that network at z = 0, T_f = 0
    F(k) = (1 - r) T_f,start + r T_f,reverse                     eqs 39-40 (time) or the state blend
    F(k) clipped to +-estimate_limit (when > 0)

One network alone (``NETWORK``: a network of any region, e.g. trained on a recorded log with region=all, at its
own sample time) is the same step with F(k) = T_f(k) of that network (clipped likewise).

A network with extra inputs (model.inputs) also computes their features f(k) of v_i(k) and the encoder
reading x_meas(k) (``mbnn.input_features``), which every net's hidden layer reads beside the velocities,
and adds its additive net: T_f(k) = phi z(k) + sigma1 v_i(k) + a_nn(f(k)). With 'ripple' or 'position'
the C step and the ONNX graph take x_meas (m) as an input; without extra inputs both are as before.

SI units: v in m/s, t in s, forces in N. The C file has no dependency beyond <math.h>, no
allocation and no mutable globals: all state is in ``lugre_mbnn_state``, owned by the caller. Text that
comes from outside (checkpoint and record paths, a record's name) enters the C comments only through
``comment_text`` (percent-encoded), so no input can end a comment or splice a line.
"""
from __future__ import annotations

import math
import urllib.parse
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError
from ..physics import layout as L
from ..physics.loop import Compensator, MBNNArrays

# blend -> (the kernel's compensator kind, the model slots it needs: 0 motion start, 1 reversal)
BLENDS = {"time": ("mbnn_time", (0, 1)), "state": ("mbnn_state", (0, 1)),
          "start": ("mbnn_start", (0,)), "reverse": ("mbnn_reverse", (1,))}
SLOT_NAMES = ("start", "reverse")
NETWORK = "network"  # one network alone, whatever its region (a log's: region=all), in slot 0: F = its T_f
STEPS = {**BLENDS, NETWORK: ("mbnn_start", (0,))}  # what a StepSpec may compute

@dataclass
class StepSpec:
    """What one exported step computes: the networks, the blend law and its parameters, the sample time."""

    arrays: MBNNArrays  # both slots; a slot a blend does not use may hold zeros (``single_arrays``)
    blend: str  # time | state | start | reverse | network (STEPS)
    compensator: Compensator  # t1, t2, exit/standstill velocity, rearm and blend time, estimate_limit
    dt: float  # s, the sample time (the state blend's standstill timer counts it)
    # slot name (``name``) -> {"path", "sha256"} of its checkpoint, and optionally "record": {"name", "path",
    # "sha256"} of the log it was trained on
    provenance: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.blend not in STEPS:
            raise ConfigError(f"blend: must be one of {', '.join(STEPS)} (got {self.blend!r})")
        if self.compensator.kind != STEPS[self.blend][0]:
            raise ConfigError(f"blend: compensator kind {self.compensator.kind!r} is not {STEPS[self.blend][0]!r}")
        for name in ("W1", "b1", "w2", "b2", "scale", "c", "sigma1", "prior", "lead", "extra", "aW1", "ab1", "aw2",
                     "ab2", "alin", "ascale"):
            if not np.isfinite(getattr(self.arrays, name)[list(self.slots)]).all():
                field_name = "checkpoint" if self.blend == NETWORK else f"{SLOT_NAMES[self.slots[0]]}_checkpoint"
                raise ConfigError(f"{field_name}: non-finite network weights ({name})")

    @property
    def slots(self) -> tuple[int, ...]:
        return STEPS[self.blend][1]

    def name(self, slot: int) -> str:
        """The network in ``slot`` as the C identifiers, comments and export.json name it."""
        return NETWORK if self.blend == NETWORK else SLOT_NAMES[slot]

    @property
    def q(self) -> np.ndarray:
        return self.compensator.row()

    @property
    def n_extra(self) -> int:
        """The extra feature columns of W1 (model.inputs; 0: velocity-only networks)."""
        return self.arrays.W1.shape[-1] - 4

    def extra_count(self, slot: int) -> int:
        """How many extra features the network in ``slot`` computes (0: none, the velocity-only step)."""
        return int(self.arrays.extra[slot, L.X_COUNT])

    @property
    def needs_position(self) -> bool:
        """Whether a network reads the encoder position (model.inputs 'ripple' or 'position'): the step
        then takes x_meas (m) too."""
        e = self.arrays.extra
        return any(e[s, L.X_COUNT] > 0.5 and (e[s, L.X_RIPPLE] > 0.5 or e[s, L.X_POSITION] > 0.5) for s in self.slots)

    def hidden(self, slot: int) -> list[int]:
        """Rows computed per net: trailing rows whose output weight is zero add exactly 0 and are left out."""
        w2 = self.arrays.w2[slot]
        return [int(np.flatnonzero(w2[n])[-1]) + 1 if w2[n].any() else 0 for n in range(3)]


def single_arrays(export: dict, slot: int) -> MBNNArrays:
    """One network's ``LuGreMBNN.export()`` in its kernel slot, zeros in the other (which then yields T_f = 0)."""
    H, C = export["W1"].shape[1:]
    Ha, E = export["aW1"].shape
    empty = MBNNArrays(np.zeros((2, 3, H, C)), np.zeros((2, 3, H)), np.zeros((2, 3, H)), np.zeros((2, 3)),
                       np.ones((2, 3, 2)), np.ones((2, 3)), np.zeros(2), np.zeros((2, L.N_PRIOR)), np.zeros(2),
                       np.zeros((2, L.N_EXTRA)), np.zeros((2, Ha, E)), np.zeros((2, Ha)), np.zeros((2, Ha)),
                       np.zeros(2), np.zeros((2, E)), np.ones((2, 2)))
    for key, value in export.items():
        getattr(empty, key)[slot] = value
    return empty


# ----------------------------------------------------------------------------------------------
# C
# ----------------------------------------------------------------------------------------------
def _lit(x: float) -> str:
    """A C double literal that reads back as exactly x (Python's shortest round-trip repr)."""
    x = float(x)
    assert math.isfinite(x), x
    s = repr(x)
    return s if ("." in s or "e" in s) else s + ".0"


def _array(values: np.ndarray, indent: str = "    ") -> str:
    a = np.asarray(values, dtype=np.float64)
    if a.ndim == 1:
        return "{" + ", ".join(_lit(v) for v in a) + "}"
    inner = (",\n" + indent).join(_array(row, indent + "    ") for row in a)
    return "{\n" + indent + inner + "}"


COMMENT_SAFE = "/:@+=,() "  # beside A-Z a-z 0-9 _ . - ~, the characters comment_text leaves as they are


def comment_text(text) -> str:
    """``text`` as it may stand inside a C block comment: percent-encoded (RFC 3986, of its UTF-8 bytes) outside
    A-Z a-z 0-9 _ . - ~ and ``COMMENT_SAFE``. With no '*' there is no ``*/`` or ``/*``, with no '?' no trigraph,
    with no backslash or control character no line splice or break, and every byte is printable ASCII;
    ``urllib.parse.unquote`` gives the text back."""
    return urllib.parse.quote(str(text), safe=COMMENT_SAFE)


def _provenance_lines(spec: StepSpec) -> list[str]:
    lines = ["  (paths percent-encoded outside A-Z a-z 0-9 _ . - ~ / : @ + = , ( ) and space)"]
    for slot in spec.slots:
        p = spec.provenance.get(spec.name(slot), {})
        where = comment_text(p["path"]) if "path" in p else "(not from a file)"
        lines.append(f"  {spec.name(slot)} network: {where}")
        lines.append(f"    sha256 {comment_text(p.get('sha256', '-'))}")
        rec = p.get("record")
        if rec:
            lines.append(f"    trained on the record {comment_text(rec.get('name', '-'))}: {comment_text(rec.get('path', '-'))}")
            lines.append(f"    record sha256 {comment_text(rec.get('sha256', '-'))}")
    return lines


def _blend_lines(spec: StepSpec) -> list[str]:
    q = spec.q
    if spec.blend == "time":
        return [f"  blend: time, eqs 39-40: r = min(1, max(0, (t - t1) / (t2 - t1))), t1 = {_lit(q[L.Q_T1])} s, "
                f"t2 = {_lit(q[L.Q_T2])} s"]
    if spec.blend == "state":
        return ["  blend: state: r ramps 0 -> 1 over blend_time from the sample where |v_meas| >= exit_velocity,",
                "    r = min(1, (t - t_on) / blend_time); back to r = 0 (re-armed) after |v_meas| < standstill_velocity",
                f"    for rearm_time (counted in steps of dt): exit_velocity = {_lit(q[L.Q_VEXIT])} m/s, "
                f"standstill_velocity = {_lit(q[L.Q_VSTILL])} m/s,",
                f"    rearm_time = {_lit(q[L.Q_REARM])} s, blend_time = {_lit(q[L.Q_BLEND])} s"]
    if spec.blend == NETWORK:
        return ["  one network, no blend: F = T_f (r = 0; t is not used)"]
    return [f"  blend: {spec.blend}: the {spec.blend} network alone (r = {0 if spec.blend == 'start' else 1})"]


def _feature_terms(spec: StepSpec, slot: int) -> list[str]:
    """The extra features of one network, in order (learning.mbnn.input_features), as formulas."""
    e = spec.arrays.extra[slot]
    terms = []
    if e[L.X_DIRECTION] > 0.5:
        terms.append(f"tanh(v_i(k) / {_lit(e[L.X_VEPS])})")
    if e[L.X_RIPPLE] > 0.5:
        for j in range(1, int(e[L.X_HARMONICS]) + 1):
            terms += [f"sin(2 pi {j} x_meas / {_lit(e[L.X_PITCH])})", f"cos(2 pi {j} x_meas / {_lit(e[L.X_PITCH])})"]
    if e[L.X_POSITION] > 0.5:
        terms.append(f"x_meas / {_lit(e[L.X_XSCALE])}")
    return terms


def _extra_lines(spec: StepSpec) -> list[str]:
    if not spec.n_extra:
        return []
    lines = ["Extra inputs (model.inputs), x_meas(k) the encoder position (m):",
             "  features f(k): " + "; ".join(f"{spec.name(s)} [{', '.join(_feature_terms(spec, s)) or 'none'}]"
                                            for s in spec.slots),
             "  every net also reads them: pre_j += FW_j . f(k) (W1 columns 4, 5, ...)",
             "  a_nn(f) = a_scale (sum_j aw2_j tanh(a_c (aW1_j . f + ab1_j)) / a_c + ab2 + alin . f)",
             "  T_f(k) = phi z(k) + sigma_f v_i(k) + a_nn(f(k))                                 N",
             "  (a network without extra inputs: none of this)"]
    return lines


def _comment(spec: StepSpec, title: str) -> str:
    """The comment block of both files. Every line is fixed text, numbers or ``comment_text`` of outside text;
    a line that could still end the comment, splice a line or form a trigraph is a bug (ValueError)."""
    q, nets = spec.q, spec.slots
    which = ("the network" if spec.blend == NETWORK else
             "Per network (0 motion start, 1 velocity reversal)" if len(nets) == 2 else f"The {spec.name(nets[0])} network")
    body = [
        f"{title}",
        "Generated by lugre_torch (lugre_torch.deploy) from trained LuGre MBNN checkpoints; do not edit.",
        "",
        "One sample of the LuGre MBNN friction compensator, as lugre_torch's compiled loop",
        "(_kernels.closed_loop) runs it. SI units: v in m/s, t in s, force in N.",
        f"Sample time dt = {_lit(spec.dt)} s ({1.0 / spec.dt:g} Hz); call lugre_mbnn_step once per sample, in order.",
        "",
        f"{which[0].upper() + which[1:]}, with its input lead L (samples):",
        "  v_i(k)   = v_meas(k) + L (v_meas(k) - v_meas(k-1)),  v_meas(-1) = v_meas(-2) = v_meas(0)",
        "  v_i(k-1) = v_meas(k-1) + L (v_meas(k-1) - v_meas(k-2))",
        "  net(u0, u1) = out_scale (sum_j w2_j tanh(c pre_j) / c + b2)                    eqs 18-20, 41",
        "    pre_j = W1_j . [u0/in_scale, u1/in_scale, |u0/in_scale|, |u1/in_scale|] + b1_j",
        "  theta = net_theta(v_i(k), 0), varphi = net_varphi(v_i(k), v_i(k-1)), phi = net_phi(v_i(k), 0)",
        "  residual networks weight those by w and add the analytic functions of their prior LuGre (eqs 14, 16, 17):",
        "    w = 1 for |v_i(k)| <= v_c, 0.5 (1 + cos(pi (|v_i(k)| - v_c) / v_c)) up to 2 v_c, 0 beyond",
        "      (v_c: the network's correction span; w = 1 for v_c = 0),",
        "    r = 0 for |v_i(k)| <= v_r, 0.5 (1 - cos(pi (|v_i(k)| - v_r) / v_r)) up to 2 v_r, 1 beyond",
        "      (v_r: the network's rest speed; r = 1 for v_r = 0),",
        "    g(v) = Fc + (Fs - Fc) exp(-(|v|/vs)^delta) (Fc without Stribeck), h = T/2,",
        "    den = 1 + h sigma0 |v_i(k)| / g(v_i(k)),  theta = w theta + h / den,",
        "    varphi = w r varphi + (1 - h sigma0 |v_i(k-1)| / g(v_i(k-1))) / den,",
        "    phi = w phi + sigma0 (1 - sigma1 |v_i(k)| / g(v_i(k)))",
        "  varphi = max(-1, varphi) (eq 16's lower bound: below it z would grow, flipping sign each sample),",
        "    and min(1, varphi) where v_r > 0 (its upper bound: above it z would grow wherever the stage stays)",
        "  z(k)   = varphi z(k-1) + theta (v_i(k) + v_i(k-1))                              eq 15, m",
        "  T_f(k) = phi z(k) + sigma_f v_i(k)                                              eqs 13, 24, N",
        "  a non-finite z(k) or T_f(k) restarts that network: z = 0, T_f = 0",
        *_extra_lines(spec),
        *(["The force: F = T_f"] if spec.blend == NETWORK else ["The force: F = (1 - r) T_f,start + r T_f,reverse"]),
        *_blend_lines(spec),
    ]
    if q[L.Q_CLIP] > 0:
        body.append(f"  F is clipped to +-{_lit(q[L.Q_CLIP])} N (an estimate beyond that is a diverged network)")
    body += ["", "Networks (hidden rows per net: theta, varphi, phi; input lead in samples):"]
    for slot in nets:
        body.append(f"  {spec.name(slot)}: hidden {spec.hidden(slot)}, lead {_lit(spec.arrays.lead[slot])}, "
                    f"residual {'yes' if spec.arrays.prior[slot, L.R_ON] > 0.5 else 'no'}"
                    + "".join(f", {name} {_lit(spec.arrays.prior[slot, field])} m/s"
                              for name, field in (("v_c", L.R_SPAN), ("v_r", L.R_REST))
                              if spec.arrays.prior[slot, L.R_ON] > 0.5 and spec.arrays.prior[slot, field] > 0))
    body += ["", "Checkpoints:", *_provenance_lines(spec)]
    for line in body:
        if any(bad in line for bad in ("*/", "/*", "??", "\\")) or not all(" " <= ch <= "~" for ch in line):
            raise ValueError(f"export comment line not safe in C: {line!r}")
    return "/*\n" + "\n".join((" * " + line).rstrip() for line in body) + "\n */\n"


def _step_signature(spec: StepSpec) -> str:
    """The C step's signature: with position inputs it also takes the encoder reading x_meas (m)."""
    x = " double x_meas," if spec.needs_position else ""
    return f"double lugre_mbnn_step(lugre_mbnn_state *s, double v_meas,{x} double t)"


def _step_doc(spec: StepSpec) -> str:
    if spec.needs_position:
        return ("/* The compensation force (N) for the sample at time t (s) whose measured velocity is v_meas (m/s)\n"
                "   and encoder position x_meas (m, the networks' position inputs). */")
    return "/* The compensation force (N) for the sample at time t (s) whose measured velocity is v_meas (m/s). */"
