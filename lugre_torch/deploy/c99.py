"""The exported step (``deploy.step``) as dependency-free C99: ``c_header``, ``c_source``.

The C file has no dependency beyond <math.h>, no allocation and no mutable globals: all state is in
``lugre_mbnn_state``, owned by the caller; outside text enters its comments only through ``comment_text``.
"""
from __future__ import annotations

import math

from ..physics import layout as L
from .step import StepSpec, _array, _comment, _lit, _step_doc, _step_signature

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


def _c_call(spec: StepSpec, i: int, slot: int) -> str:
    """The step's lines that run network ``slot`` into f[i]: its lead-advanced inputs, features, lm_mbnn."""
    E = spec.n_extra
    x_arg = "x_meas" if spec.needs_position else "0.0"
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


def _c_net_parts(spec: StepSpec) -> dict[str, str]:
    """The pieces of lugre_mbnn.c that differ with extra inputs (spec.n_extra > 0) from the velocity-only step's."""
    E = spec.n_extra
    NC = 4 + E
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
    return dict(net_doc=net_doc, net_sig=net_sig, net_vars=net_vars, net_loop=net_loop, additive=additive,
                mbnn_sig_extra=mbnn_sig_extra, net_args=net_args, add_line=add_line, mbnn_doc=mbnn_doc,
                step_vars=step_vars)


def _c_network_functions(spec: StepSpec, parts: dict[str, str]) -> str:
    """lm_g (eq 6), lm_net (eqs 18-20, 41), lm_additive (extra inputs) and lm_mbnn (eqs 13-24) in C."""
    H, NC = spec.arrays.W1.shape[2], 4 + spec.n_extra
    net_doc, net_sig, net_vars, net_loop = parts["net_doc"], parts["net_sig"], parts["net_vars"], parts["net_loop"]
    additive, mbnn_doc, mbnn_sig_extra = parts["additive"], parts["mbnn_doc"], parts["mbnn_sig_extra"]
    net_args, add_line = parts["net_args"], parts["add_line"]
    return f"""/* eq 6: g(v) = Fc + (Fs - Fc) exp(-(|v|/vs)^delta), N; Fc alone without the Stribeck term */
static double lm_g(const double *pr, double v)
{{
    double r, p;
    if (!(pr[R_STRIBECK] > 0.5)) return pr[R_FC];
    r = fabs(v) / pr[R_VS];
    p = pr[R_DELTA] == 1.0 ? r : (pr[R_DELTA] == 2.0 ? r * r : pow(r, pr[R_DELTA]));
    return pr[R_FC] + (pr[R_FS] - pr[R_FC]) * exp(-p);
}}

/* the weight of a residual network's correction: 1 up to the span (m/s), a half cosine to 0 at twice it; 1 for 0
   (1 minus it, for a rest speed > 0, is the varphi correction's rest weight) */
static double lm_weight(double span, double v)
{{
    double s;
    if (!(span > 0.0)) return 1.0;
    s = (fabs(v) - span) / span;
    if (s <= 0.0) return 1.0;
    if (s >= 1.0) return 0.0;
    return 0.5 * (1.0 + cos({_lit(math.pi)} * s));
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
    if (pr[R_ON] > 0.5) {{  /* residual: the analytic functions of eqs 17, 16, 14, the nets' part weighted */
        double g_k = lm_g(pr, v), g_p = lm_g(pr, v_prev), half_t = 0.5 * pr[R_T];
        double den = 1.0 + half_t * pr[R_S0] * fabs(v) / g_k, w = lm_weight(pr[R_SPAN], v);
        double r = pr[R_REST] > 0.0 ? 1.0 - lm_weight(pr[R_REST], v) : 1.0;  /* varphi's rest weight */
        theta = w * theta + half_t / den;
        varphi = w * varphi * r + (1.0 - half_t * pr[R_S0] * fabs(v_prev) / g_p) / den;
        phi = w * phi + pr[R_S0] * (1.0 - pr[R_S1] * fabs(v) / g_k);
    }}
    if (varphi < -1.0) varphi = -1.0;  /* eq 16's lower bound: below it z would grow, flipping sign each sample */
    if (pr[R_ON] > 0.5 && pr[R_REST] > 0.0 && varphi > 1.0) varphi = 1.0;  /* its upper bound, with a rest speed */
    zn = varphi * *z + theta * (v + v_prev);
    f = phi * zn + sigma1 * v;
{add_line}    if (!isfinite(zn) || !isfinite(f)) {{
        zn = 0.0;
        f = 0.0;
    }}
    *z = zn;
    return f;
}}

"""


def _c_step_functions(spec: StepSpec, parts: dict[str, str]) -> str:
    """lugre_mbnn_reset, lugre_mbnn_init and lugre_mbnn_step in C: the networks, the blend, the clip."""
    q = spec.q
    calls = "".join(_c_call(spec, i, slot) for i, slot in enumerate(spec.slots))
    clip = ""
    if q[L.Q_CLIP] > 0:
        lim = _lit(q[L.Q_CLIP])
        clip = f"    force = LM_MIN({lim}, LM_MAX(-{lim}, force));  /* a larger estimate is a diverged network */\n"
    reset_extra = "    s->blend_on = 0;\n    s->blend_t0 = 0.0;\n    s->blend_still = 0.0;\n" if spec.blend == "state" else ""
    step_vars = parts["step_vars"]
    return f"""void lugre_mbnn_reset(lugre_mbnn_state *s)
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
"""


def c_source(spec: StepSpec) -> str:
    """lugre_mbnn.c: the weights as static const arrays and the step, line for line the kernel's.

    With extra inputs (spec.n_extra > 0 feature columns) the nets, lm_mbnn and the step take the features
    too (``_kernels.mbnn_step_features``); without, the text is the velocity-only step's."""
    R = {name: getattr(L, name) for name in ("R_FS", "R_FC", "R_VS", "R_S0", "R_S1", "R_DELTA", "R_STRIBECK",
                                              "R_ON", "R_T", "R_SPAN", "R_REST")}
    models = "".join(_model_arrays(spec, slot) for slot in spec.slots)
    enum = ", ".join(f"{k} = {v}" for k, v in R.items())
    parts = _c_net_parts(spec)
    return (_comment(spec, "lugre_mbnn.c - LuGre MBNN friction compensator, one sample per call (C99).") + f"""
#include <math.h>

#include "lugre_mbnn.h"

/* min(a, b) and max(a, b) as Python's builtins (the kernel's): the first argument unless the second is less / greater */
#define LM_MIN(a, b) ((b) < (a) ? (b) : (a))
#define LM_MAX(a, b) ((b) > (a) ? (b) : (a))

/* the prior vector: the analytic LuGre a residual network corrects, its correction's span and its rest speed (m/s) */
enum {{ {enum} }};

{models}
""" + _c_network_functions(spec, parts) + _c_step_functions(spec, parts))
