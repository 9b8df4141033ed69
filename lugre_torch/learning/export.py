"""The closed loop's MBNN compensator as dependency-free C99 and as an ONNX graph.

Both are generated from one weight layout, the kernel's ``MBNNArrays`` (``mbnn.pair_arrays``,
``LuGreMBNN.export``), and compute per sample what ``_kernels.closed_loop`` computes for the
compensator kinds mbnn_start, mbnn_reverse, mbnn_time and mbnn_state:

    v_i(k)    = v_meas(k) + lead (v_meas(k) - v_meas(k-1))        the nets' input (model.input_lead)
    v_i(k-1)  = v_meas(k-1) + lead (v_meas(k-1) - v_meas(k-2))    v_meas(-1) = v_meas(-2) = v_meas(0)
    theta, varphi, phi = nets (eqs 18-20, activation eq 41) [+ eqs 17, 16, 14 of the prior]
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
from ..physics import _kernels as K
from ..physics import layout as L
from ..physics.loop import Compensator, MBNNArrays

# blend -> (the kernel's compensator kind, the model slots it needs: 0 motion start, 1 reversal)
BLENDS = {"time": ("mbnn_time", (0, 1)), "state": ("mbnn_state", (0, 1)),
          "start": ("mbnn_start", (0,)), "reverse": ("mbnn_reverse", (1,))}
SLOT_NAMES = ("start", "reverse")
NETWORK = "network"  # one network alone, whatever its region (a log's: region=all), in slot 0: F = its T_f
STEPS = {**BLENDS, NETWORK: ("mbnn_start", (0,))}  # what a StepSpec may compute
ONNX_OPSET = 17  # ONNX operator set of the graph (onnxruntime >= 1.13 runs it)
ONNX_IR_VERSION = 8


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
        "Generated by lugre_torch (lugre_torch.learning.export) from trained LuGre MBNN checkpoints; do not edit.",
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
        "  residual networks add the analytic functions of their prior LuGre (eqs 14, 16, 17):",
        "    g(v) = Fc + (Fs - Fc) exp(-(|v|/vs)^delta) (Fc without Stribeck), h = T/2,",
        "    den = 1 + h sigma0 |v_i(k)| / g(v_i(k)),  theta += h / den,",
        "    varphi += (1 - h sigma0 |v_i(k-1)| / g(v_i(k-1))) / den,  phi += sigma0 (1 - sigma1 |v_i(k)| / g(v_i(k)))",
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
                    f"residual {'yes' if spec.arrays.prior[slot, L.R_ON] > 0.5 else 'no'}")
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


def c_header(spec: StepSpec) -> str:
    """lugre_mbnn.h: the state struct and the three functions."""
    n = len(spec.slots)
    state_extra = ""
    if spec.blend == "state":
        state_extra = ("    int blend_on;        /* 1 from the sample |v_meas| reached exit_velocity until re-armed */\n"
                       "    double blend_t0;     /* s, the time blend_on was set */\n"
                       "    double blend_still;  /* s, standing still (|v_meas| < standstill_velocity) so far */\n")
    return (_comment(spec, "lugre_mbnn.h - LuGre MBNN friction compensator, one sample per call (C99).")
            + f"""#ifndef LUGRE_MBNN_H
#define LUGRE_MBNN_H

#define LUGRE_MBNN_DT {_lit(spec.dt)}  /* s, the sample time the networks were trained for */
#define LUGRE_MBNN_NETWORKS {n}

/* Everything the step remembers between samples; the caller owns it (no globals, no allocation). */
typedef struct {{
    double z[LUGRE_MBNN_NETWORKS];  /* m, bristle states z(k-1): {', '.join(spec.name(s) for s in spec.slots)} */
    double v_prev;       /* m/s, v_meas(k-1) */
    double v_prev2;      /* m/s, v_meas(k-2) */
    int started;         /* 0 before the first sample (which sets v_prev = v_prev2 = v_meas) */
{state_extra}}} lugre_mbnn_state;

/* Prepare a state before its first use (the same as a reset). */
void lugre_mbnn_init(lugre_mbnn_state *s);
/* Start over at rest: bristle states 0, no velocity history, blend at the start network. */
void lugre_mbnn_reset(lugre_mbnn_state *s);
{_step_doc(spec)}
{_step_signature(spec)};

#endif /* LUGRE_MBNN_H */
""")


def _extra_arrays(spec: StepSpec, slot: int) -> str:
    """A network's additive net a_nn (model.inputs) and the function of its features; '' without extra columns."""
    E = spec.n_extra
    if not E:
        return ""
    a, P, name = spec.arrays, spec.name(slot).upper(), spec.name(slot)
    Ha = a.aW1.shape[1]
    e = a.extra[slot]
    lines, i = [], 0
    if e[L.X_COUNT] > 0.5:
        if e[L.X_DIRECTION] > 0.5:
            lines.append(f"    f[{i}] = tanh(v / {_lit(e[L.X_VEPS])});")
            i += 1
        if e[L.X_RIPPLE] > 0.5:
            for j in range(1, int(e[L.X_HARMONICS]) + 1):  # w = 2 pi j / pitch, in the kernel's order of operations
                lines.append(f"    w = 2.0 * {_lit(math.pi)} * {j} / {_lit(e[L.X_PITCH])};")
                lines += [f"    f[{i}] = sin(w * x);", f"    f[{i + 1}] = cos(w * x);"]
                i += 2
        if e[L.X_POSITION] > 0.5:
            lines.append(f"    f[{i}] = x / {_lit(e[L.X_XSCALE])};")
            i += 1
    lines += [f"    f[{k}] = 0.0;" for k in range(i, E)]
    return f"""static const double {P}_AW1[{Ha}][{E}] = {_array(a.aW1[slot])};  /* a_nn: hidden layer */
static const double {P}_AB1[{Ha}] = {_array(a.ab1[slot])};
static const double {P}_AW2[{Ha}] = {_array(a.aw2[slot])};
static const double {P}_AB2 = {_lit(a.ab2[slot])};
static const double {P}_ALIN[{E}] = {_array(a.alin[slot])};  /* a_nn: linear path */
static const double {P}_ASCALE[2] = {_array(a.ascale[slot])};  /* a_nn: output scale (N), activation constant */
static const int {P}_EXTRA = {E if e[L.X_COUNT] > 0.5 else 0};  /* extra features the nets read (0: none) */

/* the {name} network's extra features of v = v_i(k) (m/s) and x = x_meas(k) (m) */
static void lm_{name}_features(double v, double x, double *f)
{{
    double w = 0.0;
    (void)v;
    (void)x;
    (void)w;
{chr(10).join(lines)}
}}
"""


def _model_arrays(spec: StepSpec, slot: int) -> str:
    a, P = spec.arrays, spec.name(slot).upper()
    H, NC = a.W1.shape[2], a.W1.shape[3]
    hidden = spec.hidden(slot)
    return f"""/* {spec.name(slot)} network */
static const double {P}_W1[3][{H}][{NC}] = {_array(a.W1[slot])};
static const double {P}_B1[3][{H}] = {_array(a.b1[slot])};
static const double {P}_W2[3][{H}] = {_array(a.w2[slot])};
static const double {P}_B2[3] = {_array(a.b2[slot])};
static const double {P}_SCALE[3][2] = {_array(a.scale[slot])};  /* input scale (m/s), output scale */
static const double {P}_C[3] = {_array(a.c[slot])};  /* activation constant of eq 41 */
static const double {P}_PRIOR[{L.N_PRIOR}] = {_array(a.prior[slot])};
static const int {P}_HIDDEN[3] = {{{hidden[0]}, {hidden[1]}, {hidden[2]}}};
static const double {P}_SIGMA1 = {_lit(a.sigma1[slot])};  /* N s/m, sigma_f of eq 24 */
static const double {P}_LEAD = {_lit(a.lead[slot])};  /* samples the nets' input velocity is advanced by */
{_extra_arrays(spec, slot)}"""


def _blend_code(spec: StepSpec) -> str:
    q = spec.q
    if spec.blend == "time":
        return (f"    r = (t - {_lit(q[L.Q_T1])}) / ({_lit(q[L.Q_T2])} - {_lit(q[L.Q_T1])});\n"
                "    r = LM_MIN(1.0, LM_MAX(0.0, r));\n"
                "    force = (1.0 - r) * f[0] + r * f[1];\n")
    if spec.blend == "state":
        return f"""    if (!s->blend_on) {{
        if (fabs(v_meas) >= {_lit(q[L.Q_VEXIT])}) {{
            s->blend_on = 1; s->blend_t0 = t; s->blend_still = 0.0;
        }}
    }} else {{
        if (fabs(v_meas) < {_lit(q[L.Q_VSTILL])}) {{
            s->blend_still += LUGRE_MBNN_DT;
            if (s->blend_still >= {_lit(q[L.Q_REARM])}) {{
                s->blend_on = 0; s->blend_still = 0.0;
            }}
        }} else {{
            s->blend_still = 0.0;
        }}
    }}
    r = s->blend_on ? LM_MIN(1.0, (t - s->blend_t0) / {_lit(q[L.Q_BLEND])}) : 0.0;
    force = (1.0 - r) * f[0] + r * f[1];
"""
    fixed = "1.0" if spec.blend == "reverse" else "0.0"
    return f"    (void)t;  /* one network: no blend */\n    r = {fixed};\n    force = f[0];\n"


def c_source(spec: StepSpec) -> str:
    """lugre_mbnn.c: the weights as static const arrays and the step, line for line the kernel's.

    With extra inputs (spec.n_extra > 0 feature columns) the nets, lm_mbnn and the step take the features
    too (``_kernels.mbnn_step_features``); without, the text is the velocity-only step's."""
    q = spec.q
    R = {name: getattr(K, name) for name in ("R_FS", "R_FC", "R_VS", "R_S0", "R_S1", "R_DELTA", "R_STRIBECK",
                                              "R_ON", "R_T")}
    H, E = spec.arrays.W1.shape[2], spec.n_extra
    NC = 4 + E
    models = "".join(_model_arrays(spec, slot) for slot in spec.slots)
    x_arg = "x_meas" if spec.needs_position else "0.0"

    def call(i: int, slot: int) -> str:
        P = spec.name(slot).upper()
        lines = (f"    vi = v_meas + {P}_LEAD * (v_meas - s->v_prev);\n"
                 f"    vp = s->v_prev + {P}_LEAD * (s->v_prev - s->v_prev2);\n")
        if not E:
            return lines + (f"    f[{i}] = lm_mbnn({P}_W1, {P}_B1, {P}_W2, {P}_B2, {P}_SCALE, {P}_C, {P}_HIDDEN, "
                            f"{P}_PRIOR, {P}_SIGMA1,\n                  vi, vp, &s->z[{i}]);\n")
        feats = f"    lm_{spec.name(slot)}_features(vi, {x_arg}, feat);\n" if spec.extra_count(slot) else ""
        return lines + feats + (
            f"    f[{i}] = lm_mbnn({P}_W1, {P}_B1, {P}_W2, {P}_B2, {P}_SCALE, {P}_C, {P}_HIDDEN, {P}_PRIOR, {P}_SIGMA1,\n"
            f"                  vi, vp, &s->z[{i}], feat, {P}_EXTRA, {P}_AW1, {P}_AB1, {P}_AW2, {P}_AB2, {P}_ALIN,\n"
            f"                  {P}_ASCALE, (int)(sizeof {P}_AB1 / sizeof {P}_AB1[0]));\n")

    calls = "".join(call(i, slot) for i, slot in enumerate(spec.slots))
    clip = ""
    if q[L.Q_CLIP] > 0:
        lim = _lit(q[L.Q_CLIP])
        clip = f"    force = LM_MIN({lim}, LM_MAX(-{lim}, force));  /* a larger estimate is a diverged network */\n"
    reset_extra = "    s->blend_on = 0;\n    s->blend_t0 = 0.0;\n    s->blend_still = 0.0;\n" if spec.blend == "state" else ""
    enum = ", ".join(f"{k} = {v}" for k, v in R.items())
    if E:
        net_doc = ("/* one coefficient net, eqs 18-20 with the activation tanh(c x)/c of eq 41; W1 rows: (v, v_prev, |v|, "
                   "|v_prev|,\n   then the nf extra features of feat) */")
        net_sig = (f"static double lm_net(const double W1[][{NC}], const double *b1, const double *w2, double b2, "
                   "const double *scale,\n                     double c, int hidden, double u0, double u1, "
                   "const double *feat, int nf)")
        net_vars, net_loop = "    int j, l;\n", "        for (l = 0; l < nf; ++l) pre += W1[j][4 + l] * feat[l];\n"
        additive = f"""
/* the additive net of the extra inputs: a_scale (sum_j aw2_j tanh(c pre_j) / c + ab2 + alin . feat),
   pre_j = aW1_j . feat + ab1_j, N; c = ascale[1] */
static double lm_additive(const double aW1[][{E}], const double *ab1, const double *aw2, double ab2, const double *alin,
                          const double *ascale, int ha, const double *feat, int nf)
{{
    double s = ab2, pre, c = ascale[1];
    int j, l;
    for (l = 0; l < nf; ++l) s += alin[l] * feat[l];
    for (j = 0; j < ha; ++j) {{
        pre = ab1[j];
        for (l = 0; l < nf; ++l) pre += aW1[j][l] * feat[l];
        s += aw2[j] * tanh(c * pre) / c;
    }}
    return ascale[0] * s;
}}
"""
        mbnn_sig_extra = (f",\n                      const double *feat, int nf, const double aW1[][{E}], const double *ab1, "
                          "const double *aw2, double ab2,\n                      const double *alin, const double *ascale, int ha")
        net_args = ", feat, nf"
        add_line = "    if (nf > 0) f += lm_additive(aW1, ab1, aw2, ab2, alin, ascale, ha, feat, nf);\n"
        mbnn_doc = ("/* eqs 13-24 for one network (nets 0 theta, 1 varphi, 2 phi): updates *z from z(k-1) to z(k) and\n"
                    "   returns T_f(k) in N, + a_nn(feat) with nf > 0 extra features; restarts a non-finite network */")
        step_vars = f"    double f[LUGRE_MBNN_NETWORKS], vi, vp, r, force, feat[{E}];\n"
    else:
        net_doc = "/* one coefficient net, eqs 18-20 with the activation tanh(c x)/c of eq 41; W1 rows: (v, v_prev, |v|, |v_prev|) */"
        net_sig = ("static double lm_net(const double W1[][4], const double *b1, const double *w2, double b2, "
                   "const double *scale,\n                     double c, int hidden, double u0, double u1)")
        net_vars, net_loop, additive, mbnn_sig_extra, net_args, add_line = "    int j;\n", "", "", "", "", ""
        mbnn_doc = ("/* eqs 13-24 for one network (nets 0 theta, 1 varphi, 2 phi): updates *z from z(k-1) to z(k) and\n"
                    "   returns T_f(k) in N; restarts a non-finite network */")
        step_vars = "    double f[LUGRE_MBNN_NETWORKS], vi, vp, r, force;\n"
    return (_comment(spec, "lugre_mbnn.c - LuGre MBNN friction compensator, one sample per call (C99).") + f"""
#include <math.h>

#include "lugre_mbnn.h"

/* min(a, b) and max(a, b) as Python's builtins (the kernel's): the first argument unless the second is less / greater */
#define LM_MIN(a, b) ((b) < (a) ? (b) : (a))
#define LM_MAX(a, b) ((b) > (a) ? (b) : (a))

/* the prior vector: the analytic LuGre a residual network corrects */
enum {{ {enum} }};

{models}
/* eq 6: g(v) = Fc + (Fs - Fc) exp(-(|v|/vs)^delta), N; Fc alone without the Stribeck term */
static double lm_g(const double *pr, double v)
{{
    double r, p;
    if (!(pr[R_STRIBECK] > 0.5)) return pr[R_FC];
    r = fabs(v) / pr[R_VS];
    p = pr[R_DELTA] == 1.0 ? r : (pr[R_DELTA] == 2.0 ? r * r : pow(r, pr[R_DELTA]));
    return pr[R_FC] + (pr[R_FS] - pr[R_FC]) * exp(-p);
}}

{net_doc}
{net_sig}
{{
    double s = 0.0, i0 = u0 / scale[0], i1 = u1 / scale[0], pre;
{net_vars}    for (j = 0; j < hidden; ++j) {{
        pre = W1[j][0] * i0 + W1[j][1] * i1 + W1[j][2] * fabs(i0) + W1[j][3] * fabs(i1) + b1[j];
{net_loop}        s += w2[j] * tanh(c * pre) / c;
    }}
    return scale[1] * (s + b2);
}}
{additive}
{mbnn_doc}
static double lm_mbnn(const double W1[3][{H}][{NC}], const double b1[3][{H}], const double w2[3][{H}], const double *b2,
                      const double scale[3][2], const double *c, const int *hidden, const double *pr, double sigma1,
                      double v, double v_prev, double *z{mbnn_sig_extra})
{{
    double theta = lm_net(W1[0], b1[0], w2[0], b2[0], scale[0], c[0], hidden[0], v, 0.0{net_args});
    double varphi = lm_net(W1[1], b1[1], w2[1], b2[1], scale[1], c[1], hidden[1], v, v_prev{net_args});
    double phi = lm_net(W1[2], b1[2], w2[2], b2[2], scale[2], c[2], hidden[2], v, 0.0{net_args});
    double zn, f;
    if (pr[R_ON] > 0.5) {{  /* residual: the analytic functions of eqs 17, 16, 14 */
        double g_k = lm_g(pr, v), g_p = lm_g(pr, v_prev), half_t = 0.5 * pr[R_T];
        double den = 1.0 + half_t * pr[R_S0] * fabs(v) / g_k;
        theta += half_t / den;
        varphi += (1.0 - half_t * pr[R_S0] * fabs(v_prev) / g_p) / den;
        phi += pr[R_S0] * (1.0 - pr[R_S1] * fabs(v) / g_k);
    }}
    zn = varphi * *z + theta * (v + v_prev);
    f = phi * zn + sigma1 * v;
{add_line}    if (!isfinite(zn) || !isfinite(f)) {{
        zn = 0.0;
        f = 0.0;
    }}
    *z = zn;
    return f;
}}

void lugre_mbnn_reset(lugre_mbnn_state *s)
{{
    int i;
    for (i = 0; i < LUGRE_MBNN_NETWORKS; ++i) s->z[i] = 0.0;
    s->v_prev = 0.0;
    s->v_prev2 = 0.0;
    s->started = 0;
{reset_extra}}}

void lugre_mbnn_init(lugre_mbnn_state *s)
{{
    lugre_mbnn_reset(s);
}}

{_step_signature(spec)}
{{
{step_vars}    if (!s->started) {{
        s->v_prev = v_meas;
        s->v_prev2 = v_meas;
        s->started = 1;
    }}
{calls}{_blend_code(spec)}    (void)r;
{clip}    s->v_prev2 = s->v_prev;
    s->v_prev = v_meas;
    return force;
}}
""")


# ----------------------------------------------------------------------------------------------
# ONNX
# ----------------------------------------------------------------------------------------------
ONNX_DOC = """One sample of the LuGre MBNN compensator (lugre_torch), float64, SI units.
Inputs: v_meas [1] (m/s), t [1] (s), v_prev [2] = (v_meas(k-1), v_meas(k-2)) (m/s), z [M] (bristle states
z(k-1) of the exported networks, m){state}.
Outputs: force [1] (N), v_prev_next [2], z_next [M]{state_out}, blend_weight [1] (r).
At the first sample pass v_prev = (v_meas, v_meas), z = 0{state_init}; then feed the *_next outputs back."""


ONNX_POSITION_DOC = """
The networks' extra inputs (model.inputs) read the encoder position: input x_meas [1] (m) of the same sample."""


def _onnx_features(spec: StepSpec, op, const, iconst, VT: str) -> str:
    """(M, E): each exported network's extra features (learning.mbnn.input_features) of its v_i(k) and x_meas,
    zero-padded to E columns; a row of zeros for a network without extra inputs."""
    E, rows = spec.n_extra, []
    x = op("Reshape", "x_meas", iconst("shape_11", [1, 1])) if spec.needs_position else None
    for m, slot in enumerate(spec.slots):
        e, cols = spec.arrays.extra[slot], []
        if e[L.X_COUNT] > 0.5:
            if e[L.X_DIRECTION] > 0.5:
                v = op("Slice", VT, iconst(f"start_{m}", [m, 0]), iconst(f"end_{m}", [m + 1, 1]))  # (1, 1): v_i(k)
                cols.append(op("Tanh", op("Div", v, const(f"v_eps_{m}", [[e[L.X_VEPS]]]))))
            if e[L.X_RIPPLE] > 0.5:
                for j in range(1, int(e[L.X_HARMONICS]) + 1):
                    wx = op("Mul", x, const(f"w_{m}_{j}", [[2.0 * math.pi * j / e[L.X_PITCH]]]))
                    cols += [op("Sin", wx), op("Cos", wx)]
            if e[L.X_POSITION] > 0.5:
                cols.append(op("Div", x, const(f"x_scale_{m}", [[e[L.X_XSCALE]]])))
        if len(cols) < E:
            cols.append(const(f"extra_pad_{m}", np.zeros((1, E - len(cols)))))
        rows.append(op("Concat", *cols, axis=1) if len(cols) > 1 else cols[0])
    return op("Concat", *rows, axis=0) if len(rows) > 1 else rows[0]


def onnx_model(spec: StepSpec):
    """The same one-sample step as an ONNX graph (float64), checked by ``onnx.checker``."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    slots = list(spec.slots)
    M = len(slots)
    a, q = spec.arrays, spec.q
    D = TensorProto.DOUBLE
    nodes, inits = [], []
    counter = [0]

    def const(name: str, value) -> str:
        inits.append(numpy_helper.from_array(np.asarray(value, dtype=np.float64), name))
        return name

    def iconst(name: str, value) -> str:
        inits.append(numpy_helper.from_array(np.asarray(value, dtype=np.int64), name))
        return name

    def op(kind: str, *inputs: str, out: str | None = None, **attrs) -> str:
        counter[0] += 1
        out = out or f"{kind.lower()}_{counter[0]}"
        nodes.append(helper.make_node(kind, list(inputs), [out], **attrs))
        return out

    E = spec.n_extra
    W1, b1, w2 = a.W1[slots][..., :4], a.b1[slots], a.w2[slots]  # (M, 3, H, 4), (M, 3, H), (M, 3, H)
    c = a.c[slots]
    prior = a.prior[slots]
    on = prior[:, L.R_ON] > 0.5
    # a plain network's prior row is replaced by harmless values and multiplied by 0
    safe = lambda col, dummy: np.where(on, prior[:, col], dummy)  # noqa: E731
    fc, fs, vs, delta = safe(L.R_FC, 1.0), safe(L.R_FS, 1.0), safe(L.R_VS, 1.0), safe(L.R_DELTA, 1.0)
    stribeck = on & (prior[:, L.R_STRIBECK] > 0.5)
    half_t = 0.5 * safe(L.R_T, 0.0)
    s0, s1 = safe(L.R_S0, 0.0), safe(L.R_S1, 0.0)

    idx0 = iconst("idx0", [0])
    one, zero = const("one", [1.0]), const("zero", [0.0])
    col = lambda values: np.asarray(values, dtype=np.float64)[:, None]  # noqa: E731 - (M, 1) per network
    # rows: networks; columns: the nets' inputs (v_i(k), v_i(k-1)), each v + lead (v - v_previous)
    cur = op("Concat", "v_meas", op("Gather", "v_prev", idx0, axis=0), axis=0)  # v_meas(k), v_meas(k-1)
    VT = op("Add", cur, op("Mul", const("lead", col(a.lead[slots])), op("Sub", cur, "v_prev")))  # (M, 2)
    absVT = op("Abs", VT)
    # the three nets of every network at once: [v, v_prev, |v|, |v_prev|] (M, 1, 1, 4) @ W1^T (M, 3, 4, H),
    # the input scale and eq 41's c folded into the weights: tanh(c (W1 u / s + b1)) / c
    feats = op("Reshape", op("Concat", VT, absVT, axis=1), iconst("shape_features", [M, 1, 1, 4]))
    W1f = np.swapaxes(W1 * (c[:, :, None, None] / a.scale[slots][:, :, 0][:, :, None, None]), -1, -2)
    pre = op("Add", op("MatMul", feats, const("W1", W1f)), const("b1", (c[:, :, None] * b1)[:, :, None, :]))
    if E:  # the extra inputs' features F (M, E) of each network, read by every net (W1 columns 4, ...), unscaled
        F = _onnx_features(spec, op, const, iconst, VT)
        W1x = np.swapaxes(a.W1[slots][..., 4:] * c[:, :, None, None], -1, -2)  # (M, 3, E, H)
        pre = op("Add", pre, op("MatMul", op("Reshape", F, iconst("shape_extra4", [M, 1, 1, E])), const("W1_extra", W1x)))
    s = op("MatMul", op("Tanh", pre), const("w2", (w2 / c[:, :, None])[:, :, :, None]))  # (M, 3, 1, 1)
    net = op("Mul", op("Add", op("Reshape", s, iconst("shape_m3", [M, 3])), const("b2", a.b2[slots])),
             const("out_scale", a.scale[slots][:, :, 1]))  # (M, 3): theta, varphi, phi of the nets
    # the prior's analytic coefficients (eqs 17, 16, 14); columns k, k-1
    g = op("Add", const("Fc", col(fc)),
           op("Mul", const("FsFc", col(np.where(stribeck, fs - fc, 0.0))),
              op("Exp", op("Neg", op("Pow", op("Div", absVT, const("vs", col(vs))), const("delta", col(delta)))))))
    ratio = op("Div", op("Mul", const("half_t_sigma0", col(half_t * s0)), absVT), g)  # h sigma0 |v| / g

    def split(x: str, n: int = 2, axis: int = 1) -> list[str]:
        outs = [f"{x}_{i}" for i in range(n)]
        nodes.append(helper.make_node("Split", [x], outs, axis=axis))
        return outs

    r_k, r_p = split(ratio)
    av_k, _ = split(absVT)
    g_k, _ = split(g)
    vi, vp = split(VT)
    den = op("Add", one, r_k)
    a_phi = op("Mul", const("sigma0", col(s0)),
               op("Sub", one, op("Div", op("Mul", const("sigma1_prior", col(s1)), av_k), g_k)))
    analytic = op("Mul", op("Concat", op("Div", const("half_t", col(half_t)), den), op("Div", op("Sub", one, r_p), den),
                            a_phi, axis=1), const("prior_on", col(on.astype(float))))
    theta, varphi, phi = split(op("Add", net, analytic), 3)  # (M, 1) each
    zn = op("Add", op("Mul", varphi, op("Unsqueeze", "z", iconst("axes1", [1]))), op("Mul", theta, op("Add", vi, vp)))
    f = op("Add", op("Mul", phi, zn), op("Mul", const("sigma1", col(a.sigma1[slots])), vi))
    if E:  # + a_nn(F): a_scale (aw2 . tanh(a_c (aW1 F + ab1)) / a_c + ab2 + alin . F), zero for a network without
        sc = a.ascale[slots]  # (M, 2): output scale, activation constant
        F3 = op("Reshape", F, iconst("shape_extra3", [M, 1, E]))
        aW1 = const("a_W1", np.swapaxes(a.aW1[slots], -1, -2) * sc[:, 1, None, None])  # (M, E, Ha), c folded in
        hid = op("Tanh", op("Add", op("MatMul", F3, aW1), const("a_b1", (a.ab1[slots] * sc[:, 1, None])[:, None, :])))
        s_hid = op("MatMul", hid, const("a_w2", (a.aw2[slots] / sc[:, 1, None])[:, :, None]))  # (M, 1, 1)
        lin = op("MatMul", F3, const("a_lin", a.alin[slots][:, :, None]))
        add = op("Add", op("Add", s_hid, const("a_b2", a.ab2[slots][:, None, None])), lin)
        f = op("Add", f, op("Reshape", op("Mul", const("a_scale", sc[:, 0, None, None]), add), iconst("shape_m1", [M, 1])))
    # zn 0 + f 0 is 0 when both are finite and NaN otherwise (x 0 never overflows)
    bad = op("IsNaN", op("Add", op("Mul", zn, zero), op("Mul", f, zero)))
    shape_m = iconst("shape_m", [M])
    op("Reshape", op("Where", bad, zero, zn), shape_m, out="z_next")
    f = op("Reshape", op("Where", bad, zero, f), shape_m)
    # the blend
    extra_in, extra_out = [], []
    if spec.blend == "time":
        r = op("Div", op("Sub", "t", const("t1", [q[L.Q_T1]])), const("t2_minus_t1", [q[L.Q_T2] - q[L.Q_T1]]))
        r = op("Min", op("Max", r, zero), one, out="blend_weight")
    elif spec.blend == "state":
        on_, t0, still = split("blend_state", 3, axis=0)
        was_on = op("Greater", on_, const("half", [0.5]))
        speed = op("Abs", "v_meas")
        leaves = op("GreaterOrEqual", speed, const("exit_velocity", [q[L.Q_VEXIT]]))
        still_now = op("Less", speed, const("standstill_velocity", [q[L.Q_VSTILL]]))
        counted = op("Add", still, const("dt", [spec.dt]))
        rearm = op("And", still_now, op("GreaterOrEqual", counted, const("rearm_time", [q[L.Q_REARM]])))
        # off: turn on when leaving the start region; on: count standstill, re-arm after rearm_time
        on_next = op("Or", op("And", was_on, op("Not", rearm)), op("And", op("Not", was_on), leaves))
        t0_next = op("Where", was_on, t0, op("Where", leaves, "t", t0))
        still_on = op("Where", still_now, op("Where", rearm, zero, counted), zero)
        still_next = op("Where", was_on, still_on, op("Where", leaves, zero, still))
        ramp = op("Min", op("Div", op("Sub", "t", t0_next), const("blend_time", [q[L.Q_BLEND]])), one)
        r = op("Where", on_next, ramp, zero, out="blend_weight")
        op("Concat", op("Cast", on_next, to=D), t0_next, still_next, axis=0, out="blend_state_next")
        extra_in = [helper.make_tensor_value_info("blend_state", D, [3])]
        extra_out = [helper.make_tensor_value_info("blend_state_next", D, [3])]
    else:
        r = op("Identity", const("r_fixed", [1.0 if spec.blend == "reverse" else 0.0]), out="blend_weight")
    if M == 2:
        f0, f1 = split(f, 2, axis=0)
        force = op("Add", op("Mul", op("Sub", one, r), f0), op("Mul", r, f1))
    else:
        force = f
    lim = q[L.Q_CLIP]
    op("Min", op("Max", force, const("minus_limit", [-lim])), const("limit", [lim]), out="force") if lim > 0 \
        else op("Identity", force, out="force")
    op("Identity", cur, out="v_prev_next")
    vals = lambda name, n: helper.make_tensor_value_info(name, D, [n])  # noqa: E731
    state = ", blend_state [3] = (on, t_on, standstill time)" if spec.blend == "state" else ""
    graph = helper.make_graph(
        nodes, "lugre_mbnn_step",
        [vals("v_meas", 1), *([vals("x_meas", 1)] if spec.needs_position else []), vals("t", 1), vals("v_prev", 2),
         vals("z", M), *extra_in],
        [vals("force", 1), vals("v_prev_next", 2), vals("z_next", M), *extra_out, vals("blend_weight", 1)],
        inits,
        doc_string=ONNX_DOC.format(state=state, state_out=", blend_state_next [3]" if state else "",
                                   state_init=", blend_state = 0" if state else "")
        + (ONNX_POSITION_DOC if spec.needs_position else ""))
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", ONNX_OPSET)],
                              producer_name="lugre_torch", ir_version=ONNX_IR_VERSION)
    for key, value in (("blend", spec.blend), ("dt_s", repr(spec.dt)), *(
            (f"{name}_sha256", p.get("sha256", "")) for name, p in spec.provenance.items())):
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(model, full_check=True)
    return model
