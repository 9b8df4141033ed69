"""The exported step (``deploy.step``) as an ONNX graph, float64: ``onnx_model`` (needs the export extra)."""
from __future__ import annotations

import math

import numpy as np

from ..physics import layout as L
from .step import StepSpec

ONNX_OPSET = 17  # ONNX operator set of the graph (onnxruntime >= 1.13 runs it)
ONNX_IR_VERSION = 8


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


class _Graph:
    """The nodes and initializers of a graph being built; ``op`` names each output ``<kind>_<n>`` in call order."""

    def __init__(self):
        from onnx import helper, numpy_helper

        self.helper, self.numpy_helper = helper, numpy_helper
        self.nodes, self.inits, self.counter = [], [], 0

    def const(self, name: str, value) -> str:
        self.inits.append(self.numpy_helper.from_array(np.asarray(value, dtype=np.float64), name))
        return name

    def iconst(self, name: str, value) -> str:
        self.inits.append(self.numpy_helper.from_array(np.asarray(value, dtype=np.int64), name))
        return name

    def op(self, kind: str, *inputs: str, out: str | None = None, **attrs) -> str:
        self.counter += 1
        out = out or f"{kind.lower()}_{self.counter}"
        self.nodes.append(self.helper.make_node(kind, list(inputs), [out], **attrs))
        return out

    def split(self, x: str, n: int = 2, axis: int = 1) -> list[str]:
        outs = [f"{x}_{i}" for i in range(n)]
        self.nodes.append(self.helper.make_node("Split", [x], outs, axis=axis))
        return outs


def _onnx_networks(g: _Graph, spec: StepSpec) -> tuple[str, str]:
    """Every network's T_f(k) (output (M,), a non-finite network restarted: z_next and T_f 0) and the nets'
    velocity pair (v_meas(k), v_meas(k-1)), eqs 13-24 with the prior's eqs 17, 16, 14 and a_nn."""
    op, const, iconst, split = g.op, g.const, g.iconst, g.split
    slots = list(spec.slots)
    M = len(slots)
    a = spec.arrays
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

    r_k, r_p = split(ratio)
    av_k, _ = split(absVT)
    g_k, _ = split(g)
    vi, vp = split(VT)
    den = op("Add", one, r_k)
    a_phi = op("Mul", const("sigma0", col(s0)),
               op("Sub", one, op("Div", op("Mul", const("sigma1_prior", col(s1)), av_k), g_k)))
    analytic = op("Mul", op("Concat", op("Div", const("half_t", col(half_t)), den), op("Div", op("Sub", one, r_p), den),
                            a_phi, axis=1), const("prior_on", col(on.astype(float))))

    def correction_weight(name: str, speed: np.ndarray) -> str:
        """correction_weight(|v_k|) of each network (M, 1): 1 up to its speed, a half cosine to 0 at twice it (a
        network of speed 0 gets a harmless 1 for its speed; the caller replaces its weight)."""
        sc = const(f"{name}_speed", col(np.where(speed > 0, speed, 1.0)))
        s = op("Min", op("Max", op("Div", op("Sub", av_k, sc), sc), zero), one)
        cos = op("Cos", op("Mul", const(f"{name}_pi", [math.pi]), s))
        return op("Mul", const(f"{name}_half", [0.5]), op("Add", one, cos))

    span = np.where(on, prior[:, L.R_SPAN], 0.0)
    if np.any(span > 0):  # the nets' part weighted by correction_weight(|v_k|): a half cosine from span to 2 span
        w = correction_weight("weight", span)
        net = op("Mul", net, op("Max", w, const("weight_no_span", col((span <= 0).astype(float)))))  # 1 without a span
    rest = np.where(on, prior[:, L.R_REST], 0.0)
    if np.any(rest > 0):  # varphi's part weighted by rest_weight = 1 - correction_weight: 0 up to rest, 1 from 2 rest
        r = op("Max", op("Sub", one, correction_weight("rest", rest)),
               const("rest_none", col((rest <= 0).astype(float))))  # 1 without a rest speed
        # (M, 3): 1, r, 1 for theta, varphi, phi
        net = op("Mul", net, op("Add", op("Mul", r, const("rest_varphi", [[0.0, 1.0, 0.0]])),
                                const("rest_others", [[1.0, 0.0, 1.0]])))
    theta, varphi, phi = split(op("Add", net, analytic), 3)  # (M, 1) each
    varphi = op("Max", varphi, const("varphi_min", -1.0))  # eq 16's lower bound: below it z would grow, flipping sign
    if np.any(rest > 0):  # its upper bound 1 for a network with a rest speed (+inf: none)
        varphi = op("Min", varphi, const("varphi_max", col(np.where(rest > 0, 1.0, np.inf))))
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
    return f, cur


def _onnx_blend(g: _Graph, spec: StepSpec) -> tuple[str, list, list]:
    """r(k) (output 'blend_weight'): eqs 39-40 (time), the state blend (``physics.loop.state_blend_step``) with its
    state as an input and an output, or a fixed network; returns r and the state's extra inputs and outputs."""
    from onnx import TensorProto

    op, const, split, helper = g.op, g.const, g.split, g.helper
    q, D = spec.q, TensorProto.DOUBLE
    one, zero = "one", "zero"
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
    return r, extra_in, extra_out


def onnx_model(spec: StepSpec):
    """The same one-sample step as an ONNX graph (float64), checked by ``onnx.checker``."""
    import onnx
    from onnx import TensorProto, helper

    M, q, D = len(spec.slots), spec.q, TensorProto.DOUBLE
    g = _Graph()
    f, cur = _onnx_networks(g, spec)
    r, extra_in, extra_out = _onnx_blend(g, spec)
    op, const, split, one = g.op, g.const, g.split, "one"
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
        g.nodes, "lugre_mbnn_step",
        [vals("v_meas", 1), *([vals("x_meas", 1)] if spec.needs_position else []), vals("t", 1), vals("v_prev", 2),
         vals("z", M), *extra_in],
        [vals("force", 1), vals("v_prev_next", 2), vals("z_next", M), *extra_out, vals("blend_weight", 1)],
        g.inits,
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
