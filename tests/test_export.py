"""The exported compensator (``scripts/export.py``): C99 and ONNX against the torch model and the compiled loop.

References: the torch model's own one-sample ``LuGreMBNN.step`` (through ``forward(method="step")``) with the
blend laws written out here from eqs 39-40 and the ``Compensator`` docstring; the compiled closed
loop (``_kernels.closed_loop``) for the same compensator; ``scripts/compensate.py``'s Table 5 figures.
The C source is compiled by the system compiler (``cc``) and called through ctypes.
"""
from __future__ import annotations

import copy
import ctypes
import hashlib
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import scriptrun
from test_data import assert_one_line_error
from references.closed_loop import run_closed_loop_external
import torch

from lugre_torch.experiments.baselines import BlendParams, mbnn_compensator
from lugre_torch.learning.checkpoint import load_model, save_checkpoint
from lugre_torch.deploy import BLENDS, STEPS, StepSpec, c_header, c_source, onnx_model, single_arrays
from lugre_torch.learning.fit import TrainConfig
from lugre_torch.learning.mbnn import LuGreMBNN, MBNNConfig, lead_velocity, pair_arrays, previous
from lugre_torch.learning.records import RegionConfig
from lugre_torch.physics.commands import make_command, time_grid
from lugre_torch.physics.friction import bilinear_coefficients
from lugre_torch.physics.loop import Compensator, Controller, PlantConfig, run_closed_loop
from lugre_torch.physics.metrics import indices
from lugre_torch.physics.params import LuGre
from lugre_torch.physics.sensors import Sensors

ROOT = Path(__file__).resolve().parents[1]
CC = shutil.which("cc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler 'cc' on PATH: the exported C cannot be compiled here")
try:
    import onnx
    import onnxruntime as ort
except ImportError:
    onnx = ort = None
needs_onnx = pytest.mark.skipif(ort is None, reason="onnx / onnxruntime not installed (pip install -e '.[export]')")
PLANT = PlantConfig()


def make_checkpoint(path: Path, region: str, seed: int, dt: float | None = None, log: dict | None = None,
                    span: float = 0.0, rest: float = 0.0, **model) -> Path:
    """A residual MBNN on a prior away from Table 1, with small random corrections, saved as training saves it
    (at sample time ``dt``, default plant.dt; ``log``: as a run on a recorded log saves it, data kind 'file';
    ``span``: its correction span, ``rest``: its rest speed, m/s)."""
    from lugre_torch.learning.data import DataConfig

    cfg = TrainConfig(model=MBNNConfig(**model), region=RegionConfig.preset(region),
                      plant=PlantConfig() if dt is None else PlantConfig(dt=dt),
                      data=DataConfig() if log is None else DataConfig(kind="file", name="emps", path=log["path"]))
    torch.manual_seed(seed)  # the hidden layers' initialization
    net = LuGreMBNN(cfg.model, cfg.plant.nominal.friction, cfg.plant.dt, cfg.region.stribeck)
    n = cfg.plant.nominal.friction
    net.use_prior(LuGre(Fs=n.Fs * 1.2, Fc=n.Fc * 1.2, vs=n.vs * 0.9, sigma0=n.sigma0 * 0.7, sigma1=n.sigma1 * 1.1,
                        sigma2=0.0, stribeck_exponent=n.stribeck_exponent))
    net.set_correction_span(span)
    net.set_rest_speed(rest)
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for layer in (net.theta_nn, net.varphi_nn, net.phi_nn):
            w = layer.output_layer.weight
            w.copy_(1e-3 * torch.randn(w.shape, generator=g, dtype=w.dtype))  # 1e-2 makes varphi > 1: z diverges
            layer.output_layer.bias.fill_(1e-4)
            if layer.extra:  # model.inputs: their hidden-layer columns
                layer.extra_weight.copy_(0.3 * torch.randn(layer.extra_weight.shape, generator=g, dtype=w.dtype))
        if net.a_nn is not None:  # and a ~1 N additive force
            for p in (net.a_nn.linear.weight, net.a_nn.output_layer.weight):
                p.copy_(0.05 * torch.randn(p.shape, generator=g, dtype=p.dtype))
    path.parent.mkdir(parents=True, exist_ok=True)
    save_checkpoint(path, net, torch.optim.SGD(net.parameters(), lr=0.1), {}, cfg, cfg.plant.nominal, 1, {}, log)
    return path


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    """A motion-start network (Stribeck prior, lead 0.5, its correction fading from 30 mm/s to 60 mm/s and its
    varphi correction off below 2 mm/s, full from 4 mm/s: the recorded 70 mm/s sine crosses every part) and a
    reversal network (lead 0.25, 6 varphi neurons)."""
    base = tmp_path_factory.mktemp("ck")
    return (make_checkpoint(base / "start" / "checkpoint.pt", "start", 1, span=0.03, rest=0.002),
            make_checkpoint(base / "reverse" / "checkpoint.pt", "reverse", 2, hidden_varphi=6, input_lead=0.25))


@pytest.fixture(scope="module")
def models(checkpoints):
    return tuple(load_model(p) for p in checkpoints)


def spec_for(models, blend: str, blending: BlendParams | None = None) -> StepSpec:
    comp = mbnn_compensator(BLENDS[blend][0], blending or BlendParams(), PLANT)
    return StepSpec(pair_arrays(*models), blend, comp, PLANT.dt)


def loop():
    """The paper's loop (encoder, alpha-beta filter, PI + P) on the default drifted plant."""
    return PLANT.loop(Sensors(), Controller())


@pytest.fixture(scope="module")
def recorded(models):
    """A recorded closed-loop v_meas: Table 5's 70 sin(2 pi t) mm/s with the time blend, 0.6 s at rest, a restart."""
    t = time_grid(1.5, PLANT.dt)
    cmd = make_command("sin_2pi", t)
    spec = spec_for(models, "time")
    res = run_closed_loop(loop(), cmd.v, cmd.a, cmd.x, [spec.compensator], spec.arrays)
    vm = np.concatenate([res.v_meas[0], np.zeros(1200), res.v_meas[0, :1000]])
    return vm, np.arange(len(vm)) * PLANT.dt


@pytest.fixture(scope="module")
def torch_friction(models, recorded):
    """T_f of each network from the torch model's one-sample step over the recorded v_meas."""
    vm = torch.tensor(recorded[0], dtype=torch.float64)
    with torch.no_grad():
        out = [m(vm, method="step")[0].numpy() for m in models]
    assert all(np.isfinite(f).all() for f in out)
    return out


def blend_reference(blend: str, vm, t, comp: Compensator, dt: float) -> np.ndarray:
    """r(k): eqs 39-40 for 'time'; for 'state' the Compensator docstring's rule, written out here."""
    if blend in ("start", "reverse"):
        return np.full(len(t), 0.0 if blend == "start" else 1.0)
    if blend == "time":
        return np.clip((t - comp.t1) / (comp.t2 - comp.t1), 0.0, 1.0)
    r, on, t_on, still = np.zeros(len(t)), False, 0.0, 0.0
    for k in range(len(t)):
        if not on and abs(vm[k]) >= comp.exit_velocity:
            on, t_on, still = True, t[k], 0.0
        elif on:
            still = still + dt if abs(vm[k]) < comp.standstill_velocity else 0.0
            if still >= comp.rearm_time:
                on, still = False, 0.0
        r[k] = min(1.0, (t[k] - t_on) / comp.blend_time) if on else 0.0
    return r


def torch_force(blend, torch_friction, recorded, spec: StepSpec) -> np.ndarray:
    vm, t = recorded
    r = blend_reference(blend, vm, t, spec.compensator, spec.dt)
    f = (1 - r) * torch_friction[0] + r * torch_friction[1]
    lim = spec.compensator.estimate_limit
    return np.clip(f, -lim, lim) if lim > 0 else f


class CStep:
    """The generated C, compiled as a shared library, stepped through ctypes (with ``position``: the step
    of networks with position inputs, lugre_mbnn_step(s, v_meas, x_meas, t))."""

    def __init__(self, header: str, source: str, where: Path, position: bool = False):
        where.mkdir(parents=True, exist_ok=True)
        (where / "lugre_mbnn.h").write_text(header)
        (where / "lugre_mbnn.c").write_text(source)
        lib = where / "liblugre_mbnn.so"
        subprocess.run([CC, "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-O2", "-shared", "-fPIC",
                        "-o", str(lib), str(where / "lugre_mbnn.c"), "-lm"], check=True, capture_output=True)
        self.lib = ctypes.CDLL(str(lib))
        self.lib.lugre_mbnn_step.restype = ctypes.c_double
        self.lib.lugre_mbnn_step.argtypes = [ctypes.c_void_p] + [ctypes.c_double] * (3 if position else 2)
        self.state = ctypes.create_string_buffer(512)  # larger than any lugre_mbnn_state
        self.lib.lugre_mbnn_init(self.state)
        self.position = position

    def reset(self):
        self.lib.lugre_mbnn_reset(self.state)

    def __call__(self, v_meas: float, t: float, x_meas: float | None = None) -> float:
        if self.position:
            return self.lib.lugre_mbnn_step(self.state, v_meas, x_meas, t)
        return self.lib.lugre_mbnn_step(self.state, v_meas, t)

    def run(self, vm, t, xm=None) -> np.ndarray:
        self.reset()
        xm = np.zeros(len(vm)) if xm is None else xm
        return np.array([self(float(v), float(tk), float(x)) for v, tk, x in zip(vm, t, xm)])


def onnx_run(model_bytes: bytes, blend: str, vm, t, xm=None) -> np.ndarray:
    so = ort.SessionOptions()
    so.intra_op_num_threads = so.inter_op_num_threads = 1
    sess = ort.InferenceSession(model_bytes, so, providers=["CPUExecutionProvider"])
    names = [o.name for o in sess.get_outputs()]
    M = len(STEPS[blend][1])
    v_prev, z, bs, out = np.array([vm[0], vm[0]]), np.zeros(M), np.zeros(3), []
    for k, (v, tk) in enumerate(zip(vm, t)):
        feeds = {"v_meas": np.array([v]), "t": np.array([tk]), "v_prev": v_prev, "z": z}
        if xm is not None:
            feeds["x_meas"] = np.array([xm[k]])
        if blend == "state":
            feeds["blend_state"] = bs
        o = dict(zip(names, sess.run(None, feeds)))
        out.append(o["force"][0])
        v_prev, z = o["v_prev_next"], o["z_next"]
        bs = o.get("blend_state_next", bs)
    return np.array(out)


def rel_err(a, ref) -> float:
    return float(np.abs(a - ref).max() / np.abs(ref).max())


@needs_cc
@pytest.mark.parametrize("blend", list(BLENDS))
def test_c_step_equals_the_torch_step_and_the_compiled_loop(tmp_path, models, recorded, torch_friction, blend):
    spec = spec_for(models, blend)
    step = CStep(c_header(spec), c_source(spec), tmp_path)
    vm, t = recorded
    ref = torch_force(blend, torch_friction, recorded, spec)
    assert np.abs(ref).max() > 5.0  # a real friction estimate, N
    f = step.run(vm, t)
    assert rel_err(f, ref) < 1e-12, rel_err(f, ref)
    np.testing.assert_allclose(f, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
    # the compiled loop's own compensator, in its own closed loop (Table 5 command)
    tt = time_grid(1.5, PLANT.dt)
    cmd = make_command("sin_2pi", tt)
    res = run_closed_loop(loop(), cmd.v, cmd.a, cmd.x, [spec.compensator], spec.arrays)
    f_loop = step.run(res.v_meas[0], res.t)
    assert rel_err(f_loop, res.compensation[0]) < 1e-14
    # reset starts over: the same sequence again gives the same forces
    np.testing.assert_array_equal(step.run(vm[:200], t[:200]), f[:200])


@needs_onnx
@needs_cc
def test_diverging_networks_restart_and_clip_as_in_the_compiled_loop(tmp_path, models):
    """The start network's phi corrections 1e4x: its estimates hit the clip. The reversal network's theta and phi
    corrections 1e300x: its T_f = phi z overflows (torch: non-finite), so the loop restarts it."""
    wild = tuple(copy.deepcopy(m) for m in models)
    with torch.no_grad():
        wild[0].phi_nn.output_layer.weight.mul_(1e4)
        wild[1].theta_nn.output_layer.weight.mul_(1e300)
        wild[1].phi_nn.output_layer.weight.mul_(1e300)
    spec = spec_for(wild, "time")
    t = time_grid(1.5, PLANT.dt)
    cmd = make_command("sin_2pi", t)
    res = run_closed_loop(loop(), cmd.v, cmd.a, cmd.x, [spec.compensator], spec.arrays)
    vm, comp = res.v_meas[0], res.compensation[0]
    with torch.no_grad():
        tf_rev = wild[1](torch.tensor(vm), method="step")[0].numpy()
    assert not np.isfinite(tf_rev).all()  # so the loop restarted the network
    assert (np.abs(comp) == spec.compensator.estimate_limit).sum() > 100  # and clipped
    f = CStep(c_header(spec), c_source(spec), tmp_path).run(vm, res.t)
    assert rel_err(f, comp) < 1e-14
    assert rel_err(onnx_run(onnx_model(spec).SerializeToString(), "time", vm, res.t), comp) < 1e-9


@needs_cc
@needs_onnx
@pytest.mark.parametrize("bias, rest", ((-10.0, 0.0), (10.0, 0.002)))
def test_varphi_beyond_eq_16s_bounds_is_clipped_alike_and_keeps_z_bounded(tmp_path, models, bias, rest):
    """varphi corrections of -10 put varphi far below -1: unclipped, z would grow tenfold a sample, flipping sign;
    of +10 (networks with a rest speed) far above 1: z would grow tenfold a sample. Every twin clips varphi at eq
    16's lower bound -1, and with a rest speed at its upper bound 1 too, so z stays within
    |z(k)| <= sum_j<=k |theta (v_j + v_{j-1})|, no network restarts, and the compiled loop, C and ONNX give the
    torch step's force."""
    wild = tuple(copy.deepcopy(m) for m in models)
    with torch.no_grad():
        for m in wild:
            m.set_correction_span(0.0)  # the correction at every speed
            m.set_rest_speed(rest if m.cfg.residual else 0.0)
            m.varphi_nn.output_layer.bias.fill_(bias)
    spec = spec_for(wild, "time")
    t = time_grid(1.5, PLANT.dt)
    cmd = make_command("sin_2pi", t)
    res = run_closed_loop(loop(), cmd.v, cmd.a, cmd.x, [spec.compensator], spec.arrays)
    vm, comp = res.v_meas[0], res.compensation[0]
    friction = []
    for m in wild:
        with torch.no_grad():
            vi = lead_velocity(torch.tensor(vm), m.cfg.input_lead)
            vp = previous(vi)
            theta, varphi, _ = m._coefficients(vi, vp)
            unclipped = m.varphi_nn(torch.stack([vi, vp], -1))
            if m.cfg.residual:
                unclipped = unclipped + bilinear_coefficients(vi, vp, m.T, m.prior_lugre(), m.stribeck)[1]
            tf, z = (x.numpy() for x in m(torch.tensor(vm), method="step"))
        if bias < 0:
            assert float(unclipped.max()) < -5.0 and float(varphi.min()) == -1.0 == float(varphi.max())
        elif m.cfg.residual:  # +10 but where the rest weight holds the correction off (|v_i| < 2 v_r)
            moving = vi.abs() >= 2 * rest
            assert float(unclipped[moving].min()) > 5.0 and bool(torch.all(varphi[moving] == 1.0))
            assert bool(torch.all(varphi <= 1.0)) and bool((varphi[~moving] < 1.0).any())
        assert np.all(np.abs(z) <= np.cumsum(np.abs((theta * (vi + vp)).numpy())) * (1 + 1e-12))
        friction.append(tf)
    ref = torch_force("time", friction, (vm, res.t), spec)
    assert np.isfinite(comp).all() and rel_err(comp, ref) < 1e-9
    assert rel_err(CStep(c_header(spec), c_source(spec), tmp_path).run(vm, res.t), comp) < 1e-12
    assert rel_err(onnx_run(onnx_model(spec).SerializeToString(), "time", vm, res.t), comp) < 1e-9


@needs_onnx
def test_onnx_step_equals_the_torch_step(models, recorded, torch_friction):
    for blend in BLENDS:
        spec = spec_for(models, blend)
        model = onnx_model(spec)
        onnx.checker.check_model(model, full_check=True)
        f = onnx_run(model.SerializeToString(), blend, *recorded)
        ref = torch_force(blend, torch_friction, recorded, spec)
        assert rel_err(f, ref) < 1e-9, (blend, rel_err(f, ref))
        np.testing.assert_allclose(f, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


@needs_onnx
def test_blends_see_their_own_parameters(models, recorded, torch_friction):
    """A state blend with a ramp 5x longer, unclipped: another force, still the reference's (it is no constant)."""
    blending = BlendParams(blend_time=1.0, estimate_limit_fs=0.0)
    spec = spec_for(models, "state", blending)
    f = onnx_run(onnx_model(spec).SerializeToString(), "state", *recorded)
    ref = torch_force("state", torch_friction, recorded, spec)
    assert rel_err(f, ref) < 1e-9
    assert rel_err(f, torch_force("state", torch_friction, recorded, spec_for(models, "state"))) > 1e-3


@pytest.fixture(scope="module")
def extra_checkpoints(tmp_path_factory):
    """Networks with extra inputs (model.inputs): the start one reads the ripple (3 harmonics) and the
    position, the reversal one the direction only (other feature counts: zero-padded columns)."""
    base = tmp_path_factory.mktemp("ck_extra")
    return (make_checkpoint(base / "start" / "checkpoint.pt", "start", 3, inputs=["ripple", "position"], harmonics=3,
                            span=0.03),
            make_checkpoint(base / "reverse" / "checkpoint.pt", "reverse", 4, hidden_varphi=6, input_lead=0.25,
                            inputs=["direction"], hidden_additive=5))


@needs_onnx
@needs_cc
@pytest.mark.parametrize("blend", ("time", "reverse"))
def test_c_and_onnx_steps_with_extra_inputs_equal_the_compiled_loop(tmp_path, extra_checkpoints, blend):
    """With model.inputs the C step takes x_meas (when a network reads the position: blend time) or not
    (the direction-only reversal network alone): it equals the compiled loop's compensator (1e-14), closes the
    same loop through run_closed_loop_external, and the ONNX graph and the torch step agree (1e-9)."""
    models = tuple(load_model(p) for p in extra_checkpoints)
    spec = StepSpec(single_arrays(models[1].export(), 1) if blend == "reverse" else pair_arrays(*models), blend,
                    mbnn_compensator(BLENDS[blend][0], BlendParams(), PLANT), PLANT.dt)
    assert spec.needs_position == (blend == "time")
    t = time_grid(1.0, PLANT.dt)
    cmd = make_command("sin_2pi", t)
    res = run_closed_loop(loop(), cmd.v, cmd.a, cmd.x, [spec.compensator], spec.arrays)
    vm, xm, comp = res.v_meas[0], res.x_meas[0], res.compensation[0]
    assert np.ptp(xm) > 0.02  # m: the stroke spans most of a 24 mm pitch
    header, source = c_header(spec), c_source(spec)
    assert ("double x_meas" in header) == spec.needs_position
    step = CStep(header, source, tmp_path, position=spec.needs_position)
    f = step.run(vm, res.t, xm)
    assert rel_err(f, comp) < 1e-14, rel_err(f, comp)
    # torch: each network on the recorded v_meas and x_meas (the scan; = its one-sample step, test_mbnn), blended
    with torch.no_grad():
        fr = [m(torch.tensor(vm), x_meas=torch.tensor(xm))[0].numpy() for m in models]
    r = blend_reference(blend, vm, res.t, spec.compensator, spec.dt)
    lim = spec.compensator.estimate_limit
    ref = (1 - r) * fr[0] + r * fr[1]
    ref = np.clip(ref, -lim, lim) if lim > 0 else ref
    assert rel_err(comp, ref) < 1e-9, rel_err(comp, ref)
    with torch.no_grad():  # the extra inputs act: without them the estimate differs
        plain = models[1](torch.tensor(vm), x_meas=torch.tensor(xm))[0].numpy()
        models[1].a_nn.linear.weight.zero_()
        assert np.abs(models[1](torch.tensor(vm), x_meas=torch.tensor(xm))[0].numpy() - plain).max() > 0.05
    step.reset()
    ext = run_closed_loop_external(loop(), cmd.v, cmd.a, cmd.x, step if spec.needs_position else
                                   (lambda v, tk: step(v, tk)), with_position=spec.needs_position)
    np.testing.assert_array_equal(ext.x_meas, res.x_meas)
    assert rel_err(ext.v[0], res.v[0]) < 1e-12 and rel_err(ext.compensation[0], comp) < 1e-12
    o = onnx_run(onnx_model(spec).SerializeToString(), blend, vm, res.t, xm if spec.needs_position else None)
    assert rel_err(o, comp) < 1e-9, rel_err(o, comp)


def test_the_external_loop_is_the_compiled_loop():
    """run_closed_loop_external with a Python Coulomb compensator against the kernel's 'coulomb' kind."""
    sensors = Sensors(position_noise_std=2e-8, velocity_noise_std=1e-4, seed=3)
    lp = PLANT.loop(sensors, Controller())
    t = time_grid(0.8, PLANT.dt)
    cmd = make_command("sin_2pi", t)
    fc = PLANT.nominal.friction.Fc
    ref = run_closed_loop(lp, cmd.v, cmd.a, cmd.x, [Compensator("coulomb", friction=PLANT.nominal.friction)])
    ext = run_closed_loop_external(lp, cmd.v, cmd.a, cmd.x, lambda v, tk: fc * float(np.sign(v)))
    for name in ("v", "x", "v_meas", "u", "compensation", "friction"):
        np.testing.assert_array_equal(getattr(ext, name), getattr(ref, name), err_msg=name)


def run_script(script: str, *args: str) -> subprocess.CompletedProcess:
    return scriptrun.run([sys.executable, str(ROOT / "scripts" / script), *args], cwd=ROOT, timeout=300)


@needs_onnx
@needs_cc
@pytest.mark.slow
def test_export_script_and_table5_closed_loop_with_the_c_step(tmp_path, checkpoints):
    start, reverse = checkpoints
    out = tmp_path / "export"
    proc = run_script("export.py", f"start_checkpoint={start}", f"reverse_checkpoint={reverse}", f"hydra.run.dir={out}")
    assert proc.returncode == 0, proc.stderr
    own = sorted(p.name for p in out.iterdir() if p.name != ".hydra" and p.suffix != ".log")
    assert own == ["export.json", "lugre_mbnn.c", "lugre_mbnn.h", "lugre_mbnn.onnx"]
    info = json.loads((out / "export.json").read_text())
    assert info["blend"] == "time" and info["dt_s"] == PLANT.dt
    for name, path in (("start", start), ("reverse", reverse)):
        sha = hashlib.sha256(path.read_bytes()).hexdigest()
        assert info["checkpoints"][name]["sha256"] == sha
        assert sha in (out / "lugre_mbnn.c").read_text() and sha in (out / "lugre_mbnn.h").read_text()
    assert info["networks"]["reverse"]["hidden"] == [10, 6, 10] and info["networks"]["start"]["input_lead_samples"] == 0.5
    assert info["networks"]["start"]["correction_span_m_s"] == 0.03 and info["networks"]["reverse"]["correction_span_m_s"] == 0
    text = (out / "lugre_mbnn.c").read_text()
    assert info["networks"]["start"]["rest_speed_m_s"] == 0.002 and info["networks"]["reverse"]["rest_speed_m_s"] == 0
    assert "residual yes, v_c 0.03 m/s, v_r 0.002 m/s" in text and "theta = w theta + h / den" in text  # the equations
    assert "varphi = w r varphi" in text
    for name in ("lugre_mbnn.h", "lugre_mbnn.c", "lugre_mbnn.onnx"):
        assert info["sha256"][name] == hashlib.sha256((out / name).read_bytes()).hexdigest()
    # C99 with <math.h> only, no allocation, no mutable globals (nothing in .data or .bss)
    src = (out / "lugre_mbnn.c").read_text() + (out / "lugre_mbnn.h").read_text()
    assert set(re.findall(r"#include\s+(\S+)", src)) == {"<math.h>", '"lugre_mbnn.h"'}
    assert not re.search(r"\b(malloc|calloc|realloc|free)\s*\(", src)
    assert "static const double START_W1[3][10][4]" in src
    obj = tmp_path / "lugre_mbnn.o"
    subprocess.run([CC, "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-O2", "-c", "-o", str(obj),
                    str(out / "lugre_mbnn.c")], check=True)
    if shutil.which("nm"):
        symbols = subprocess.run(["nm", str(obj)], capture_output=True, text=True, check=True).stdout.split("\n")
        writable = [s for s in symbols if re.match(r"^\S*\s+[bBdDcC]\s", s)]
        assert not writable, writable
    onnx.checker.check_model(str(out / "lugre_mbnn.onnx"), full_check=True)
    # Table 5 in the closed loop with the exported C step as the compensator, against compensate.py
    comp_dir = tmp_path / "compensate"
    proc = run_script("compensate.py", f"start_checkpoint={start}", f"reverse_checkpoint={reverse}", "~cases.table2_3",
                      "~cases.table4", "plots=false", "phase.count=1", f"hydra.run.dir={comp_dir}")
    assert proc.returncode == 0, proc.stderr
    table5 = json.loads((comp_dir / "results.json").read_text())["cases"]["table5"]["regions"]["reversal"]
    step = CStep((out / "lugre_mbnn.h").read_text(), (out / "lugre_mbnn.c").read_text(), tmp_path / "cc")
    t = time_grid(1.5, PLANT.dt)
    cmd = make_command("sin_2pi", t)
    res = run_closed_loop_external(loop(), cmd.v, cmd.a, cmd.x, step)
    ours = indices(res.t, res.v_ref[0], res.v[0], (0.9, 1.1))
    for key in ("emax", "erms"):
        assert f"{ours[key]:.3f}" == f"{table5['mbnn'][key]:.3f}", (key, ours[key], table5["mbnn"][key])
        assert ours[key] == pytest.approx(table5["mbnn"][key], rel=1e-9)
    assert table5["mbnn"]["erms"] != pytest.approx(table5["none"]["erms"], rel=1e-3)  # the compensator acts
    # simulate.py compensator=mbnn: compensation[k] is the networks' force from v_meas[k] at t[k]
    sim = tmp_path / "sim"
    proc = run_script("simulate.py", "compensator=mbnn", f"start_checkpoint={start}", f"reverse_checkpoint={reverse}",
                      "command.name=sin_2pi", "command.duration=1.5", "plot=false", "phase.count=1",
                      f"hydra.run.dir={sim}")
    assert proc.returncode == 0, proc.stderr
    d = np.load(sim / "trajectory.npz")
    np.testing.assert_allclose(step.run(d["v_meas"], d["t"]), d["compensation"], rtol=0,
                               atol=1e-14 * np.abs(d["compensation"]).max())
    np.testing.assert_allclose(d["v"], res.v[0], rtol=0, atol=1e-12)


@needs_onnx
@pytest.mark.parametrize("case, field", [
    ("missing", "start_checkpoint"), ("corrupt", "reverse_checkpoint"), ("wrong_region", "reverse_checkpoint"),
    ("blend_needs_reverse", "reverse_checkpoint"), ("bad_blend", "blend.default"), ("dt", "start_checkpoint"),
    ("unwritable", "hydra.run.dir"),
])
def test_export_bad_input_is_one_line_and_writes_nothing(tmp_path, checkpoints, case, field):
    start, reverse = map(str, checkpoints)
    out = tmp_path / "run"
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(Path(reverse).read_bytes()[:300])
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    args = {
        "missing": [f"start_checkpoint={tmp_path / 'nope.pt'}", f"reverse_checkpoint={reverse}"],
        "corrupt": [f"start_checkpoint={start}", f"reverse_checkpoint={corrupt}"],
        "wrong_region": [f"start_checkpoint={start}", f"reverse_checkpoint={start}"],
        "blend_needs_reverse": [f"start_checkpoint={start}", "blend.default=state"],
        "bad_blend": [f"start_checkpoint={start}", f"reverse_checkpoint={reverse}", "blend.default=sometimes"],
        "dt": [f"start_checkpoint={start}", f"reverse_checkpoint={reverse}", "plant.dt=0.001"],
        "unwritable": [f"start_checkpoint={start}", f"reverse_checkpoint={reverse}"],
    }[case]
    if case == "unwritable":
        out = blocker / "run"
    proc = run_script("export.py", *args, f"hydra.run.dir={out}")
    assert_one_line_error(proc, f"{field}:", out)


@needs_onnx
def test_export_single_network_needs_only_its_checkpoint(tmp_path, checkpoints, models, recorded, torch_friction):
    """blend.default=reverse from the reversal checkpoint alone: the reversal network's force, unblended."""
    out = tmp_path / "run"
    proc = run_script("export.py", f"reverse_checkpoint={checkpoints[1]}", "blend.default=reverse", f"hydra.run.dir={out}")
    assert proc.returncode == 0, proc.stderr
    info = json.loads((out / "export.json").read_text())
    assert list(info["checkpoints"]) == ["reverse"] and info["onnx"]["inputs"]["z"] == [1]
    f = onnx_run((out / "lugre_mbnn.onnx").read_bytes(), "reverse", *recorded)
    ref = torch_force("reverse", torch_friction, recorded, spec_for(models, "reverse"))
    assert rel_err(f, ref) < 1e-9


def test_blend_keys_are_compensate_s():
    """simulate.py's and export.py's blend.* compose to compensate.py's blend.* (one family, BlendParams): the
    same keys and defaults, except that export.py leaves the three a reproduce run chooses (default, t1, t2)
    null until it has looked for that choice."""
    from dataclasses import asdict

    from hydra import compose, initialize_config_dir

    from lugre_torch.cli import store  # noqa: F401 - the schemas and group options in the ConfigStore

    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        blend = dict(compose(config_name="compensate").blend)
        assert blend == {**asdict(BlendParams()), "default": "time"}
        assert dict(compose(config_name="simulate").blend) == blend
        assert dict(compose(config_name="export").blend) == {**blend, "default": None, "t1": None, "t2": None}


@pytest.mark.parametrize("script, args", [
    ("export.py", ["start_checkpoint=a.pt", "reverse_checkpoint=b.pt"]),
    ("simulate.py", ["compensator=mbnn", "start_checkpoint=a.pt", "reverse_checkpoint=b.pt"]),
])
@pytest.mark.parametrize("old, new", [("blend=state", "blend.default=state"), ("blending.t1=0.3", "blend.t1"),
                                      ("blending.estimate_limit_fs=0", "blend.estimate_limit_fs"),
                                      ("blending.rearm_time=1", "blend.rearm_time")])
def test_old_blend_keys_name_the_new_one(tmp_path, script, args, old, new):
    """blend=<name> and blending.* are gone from export.py and simulate.py: one line naming the blend.* key."""
    out = tmp_path / "run"
    proc = run_script(script, *args, old, f"hydra.run.dir={out}")
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    key = old.split("=")[0]
    assert len(lines) == 1 and lines[0].startswith(f"error: {key}: no longer") and new in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout and not out.exists()


def test_a_failed_write_leaves_no_file(tmp_path):
    """write_atomically: the third file cannot be written (its temporary name is a directory): none is left."""
    from lugre_torch.errors import ConfigError
    from lugre_torch.experiments.export import FILES, write_atomically

    (tmp_path / f".{FILES[2]}.tmp").mkdir()
    with pytest.raises(ConfigError, match=r"^hydra\.run\.dir: cannot write"):
        write_atomically(tmp_path, {name: b"x" for name in FILES})
    assert sorted(p.name for p in tmp_path.iterdir()) == [f".{FILES[2]}.tmp"]


# --- what is written into the C: nothing a user typed ends a comment ------------------------------------------

NASTY = "we*/ird ??/ /* end \\ \"q\" ünï\ncode(); // ?\t%41"  # ends a comment, trigraph, splice, break, %


@needs_cc
def test_outside_text_cannot_break_the_generated_c(tmp_path, models):
    """A checkpoint or record path holding */, /*, ??/, a backslash, a line break, quotes and non-ASCII: the C
    (strict C99, -Werror) compiles, none of it stands in the comment as typed, and it decodes back exactly."""
    from urllib.parse import unquote

    from lugre_torch.deploy import step as E
    from lugre_torch.deploy import NETWORK, comment_text

    assert unquote(comment_text(NASTY)) == NASTY
    assert not set(comment_text(NASTY)) & set("*?\\\n\t\"")
    paths = {"start": {"path": f"/runs/{NASTY}/selected_start.pt", "sha256": NASTY},
             "reverse": {"path": f"/runs/{NASTY}/selected_reverse.pt", "sha256": "0" * 64}}
    spec = StepSpec(pair_arrays(*models), "time", mbnn_compensator("mbnn_time", BlendParams(), PLANT), PLANT.dt, paths)
    header, source = c_header(spec), c_source(spec)
    assert "we*/ird" not in header + source and comment_text(paths["start"]["path"]) in header
    step = CStep(header, source, tmp_path / "pair")  # -std=c99 -pedantic -Wall -Wextra -Werror
    vm, t = np.full(50, 0.01), np.arange(50) * PLANT.dt
    ref = CStep(c_header(spec_for(models, "time")), c_source(spec_for(models, "time")), tmp_path / "plain")
    np.testing.assert_array_equal(step.run(vm, t), ref.run(vm, t))  # the comment changed nothing else
    one = StepSpec(single_arrays(models[0].export(), 0), NETWORK, Compensator("mbnn_start"), PLANT.dt,
                   {NETWORK: {"path": NASTY, "sha256": "x", "record": {"name": NASTY, "path": NASTY, "sha256": NASTY}}})
    CStep(c_header(one), c_source(one), tmp_path / "one")
    with pytest.raises(ValueError, match="not safe in C"):  # the guard: raw text in a comment line is refused
        E._comment(one, "title */ x")


@needs_onnx
@needs_cc
def test_export_script_from_a_directory_whose_name_ends_a_comment(tmp_path, checkpoints):
    """Checkpoints under '.../run*/x/': export.py writes C that compiles strictly, and export.json keeps the path."""
    from urllib.parse import unquote

    where = tmp_path / "run*" / "x /*y"
    where.mkdir(parents=True)
    start, reverse = where / "selected_start.pt", where / "selected_reverse.pt"
    shutil.copy(checkpoints[0], start)
    shutil.copy(checkpoints[1], reverse)
    out = tmp_path / "export"
    proc = run_script("export.py", f"start_checkpoint='{start}'", f"reverse_checkpoint='{reverse}'",
                      f"hydra.run.dir={out}")
    assert proc.returncode == 0, proc.stderr
    info = json.loads((out / "export.json").read_text())
    assert info["checkpoints"]["start"]["path"] == str(start)
    src = (out / "lugre_mbnn.c").read_text()
    found = re.search(r"start network: (.+)$", src, re.M).group(1)
    assert unquote(found) == str(start) and "*/x" not in src
    subprocess.run([CC, "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-c", "-o", str(tmp_path / "a.o"),
                    str(out / "lugre_mbnn.c")], check=True)


# --- the blend a reproduce run chose ---------------------------------------------------------------------------

def reproduce_dir(base: Path, checkpoints, chosen: dict | None, name: str = "rep") -> Path:
    """A reproduce run directory as reproduce.py leaves it: selected_start.pt, selected_reverse.pt and results.json
    whose selection.chosen holds ``chosen`` (None: a results.json without selection, selection.enabled=false)."""
    d = base / name
    d.mkdir()
    shutil.copy(checkpoints[0], d / "selected_start.pt")
    shutil.copy(checkpoints[1], d / "selected_reverse.pt")
    results = {"cases": {}} if chosen is None else {"cases": {}, "selection": {"chosen": {
        "input_lead": 0.5, "start_epochs": 1, "reverse_epochs": 1, "rounds": 0, "inputs": [], **chosen}}}
    (d / "results.json").write_text(json.dumps(results))
    return d


@needs_onnx
@pytest.mark.parametrize("case", ["beside", "override", "results_key", "state", "no_selection"])
def test_export_takes_the_blend_the_run_chose(tmp_path, checkpoints, models, recorded, torch_friction, case):
    """Beside the checkpoints (or named by results=) a reproduce run's selection.chosen sets blend.default, t1 and
    t2; a blend.* given on the command line wins; without a selection the defaults (0.4 s, 0.6 s). The exported
    step's force is the reference blend of those values (and not of the defaults)."""
    chosen = {"blend_default": "state" if case == "state" else "time", "blend_t1": 0.3, "blend_t2": 0.4}
    run = reproduce_dir(tmp_path, checkpoints, None if case == "no_selection" else chosen)
    start, reverse = run / "selected_start.pt", run / "selected_reverse.pt"
    args = [f"start_checkpoint={start}", f"reverse_checkpoint={reverse}"]
    if case == "override":
        args.append("blend.t1=0.35")
    if case == "results_key":  # the checkpoints elsewhere: results= names the run (its directory)
        args = [f"start_checkpoint={checkpoints[0]}", f"reverse_checkpoint={checkpoints[1]}", f"results={run}"]
    out = tmp_path / "export"
    proc = run_script("export.py", *args, f"hydra.run.dir={out}")
    assert proc.returncode == 0, proc.stderr
    info = json.loads((out / "export.json").read_text())
    b = info["blend_parameters"]
    want = {"beside": ("time", 0.3, 0.4), "override": ("time", 0.35, 0.4), "results_key": ("time", 0.3, 0.4),
            "state": ("state", 0.3, 0.4), "no_selection": ("time", 0.4, 0.6)}[case]
    assert (info["blend"], b["t1_s"], b["t2_s"]) == want
    assert b["chosen_from"] == (None if case == "no_selection" else str((run / "results.json").absolute()))
    assert b["taken_from_results"] == {"no_selection": [], "override": ["blend.default", "blend.t2"]}.get(
        case, ["blend.default", "blend.t1", "blend.t2"])
    f = onnx_run((out / "lugre_mbnn.onnx").read_bytes(), want[0], *recorded)
    ref = torch_force(want[0], torch_friction, recorded, spec_for(models, want[0], BlendParams(t1=want[1], t2=want[2])))
    assert rel_err(f, ref) < 1e-9, rel_err(f, ref)
    if case != "no_selection":  # the defaults' blend is another force: the choice acts
        other = torch_force(want[0], torch_friction, recorded, spec_for(models, want[0]))
        assert rel_err(f, other) > 1e-3


@needs_onnx
@pytest.mark.parametrize("case, field", [
    ("results_missing", "results"), ("results_no_selection", "results"), ("results_not_json", "results"),
    ("beside_not_json", "results"), ("chosen_bad", "results"), ("epoch_mismatch", "results"),
    ("chosen_t2_vs_given_t1", "blend.t2"), ("one_and_pair", "start_checkpoint"), ("one_and_blend", "blend.default"),
    ("one_and_results", "results"), ("one_missing", "checkpoint"), ("one_corrupt", "checkpoint"),
])
def test_export_bad_choice_or_network_is_one_line(tmp_path, checkpoints, case, field):
    chosen = {"blend_default": "time", "blend_t1": 0.3, "blend_t2": 0.4}
    run = reproduce_dir(tmp_path, checkpoints, {**chosen, "start_epochs": 7} if case == "epoch_mismatch" else
                        {**chosen, "blend_t2": 0.2} if case == "chosen_bad" else
                        None if case == "results_no_selection" else chosen)
    if case == "beside_not_json":
        (run / "results.json").write_text("{not json")
    pair = [f"start_checkpoint={run / 'selected_start.pt'}", f"reverse_checkpoint={run / 'selected_reverse.pt'}"]
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(checkpoints[0].read_bytes()[:200])
    (tmp_path / "plain.json").write_text("[1, 2")
    args = {
        "results_missing": [*pair, f"results={tmp_path / 'none.json'}"],
        "results_no_selection": [*pair, f"results={run / 'results.json'}"],
        "results_not_json": [*pair, f"results={tmp_path / 'plain.json'}"],
        "beside_not_json": pair, "chosen_bad": pair, "epoch_mismatch": pair,
        "chosen_t2_vs_given_t1": [*pair, "blend.t1=0.5"],
        "one_and_pair": [f"checkpoint={checkpoints[0]}", f"start_checkpoint={checkpoints[0]}"],
        "one_and_blend": [f"checkpoint={checkpoints[0]}", "blend.default=time"],
        "one_and_results": [f"checkpoint={checkpoints[0]}", f"results={run}"],
        "one_missing": [f"checkpoint={tmp_path / 'nope.pt'}"],
        "one_corrupt": [f"checkpoint={corrupt}"],
    }[case]
    out = tmp_path / "out"
    proc = run_script("export.py", *args, f"hydra.run.dir={out}")
    assert_one_line_error(proc, f"{field}:", out)


@needs_onnx
@needs_cc
@pytest.mark.slow
def test_export_of_a_reproduce_run_gives_its_tables(tmp_path):
    """A tiny reproduce run whose selection can only choose t1 / t2 = 0.3 / 0.4 s: export.py of its selected_*.pt
    exports that blend, and the exported C step in the closed loop of Tables 2-3's command gives results.json's
    motion-start 'mbnn' Emax and Erms to 1e-9 (the default 0.4 / 0.6 s blend does not)."""
    rep = tmp_path / "rep"
    tiny = [f"{r}_region.{k}" for r in ("start", "reverse") for k in ("n_train=2", "n_heldout=1", "duration=0.3")]
    proc = run_script("reproduce.py", "max_epochs=1", "robustness.enabled=false", "plots=false", *tiny,
                      "model.hidden=3", "model.v_max=0.06", "tensorboard=false", "patience=0",
                      "reverse_region.frequency_hz=[3,5]", "selection.input_lead=[0.5]", "phase.count=1",
                      "selection.phase_count=2", "training.rounds=0", "selection.blend_default=[time]",
                      "selection.blend_t1=[0.3]", "selection.blend_ramp=[0.1]", f"hydra.run.dir={rep}")
    assert proc.returncode == 0, proc.stderr
    res = json.loads((rep / "results.json").read_text())
    chosen = res["selection"]["chosen"]
    assert (chosen["blend_default"], chosen["blend_t1"], chosen["blend_t2"]) == ("time", 0.3, 0.4)
    out = tmp_path / "export"
    proc = run_script("export.py", f"start_checkpoint={rep / 'selected_start.pt'}",
                      f"reverse_checkpoint={rep / 'selected_reverse.pt'}", f"hydra.run.dir={out}")
    assert proc.returncode == 0, proc.stderr
    b = json.loads((out / "export.json").read_text())["blend_parameters"]
    assert (b["t1_s"], b["t2_s"]) == (0.3, 0.4)
    case = res["cases"]["table2_3"]
    cell = case["regions"]["start"]["mbnn"]
    t = time_grid(2.5, PLANT.dt)
    cmd = make_command("sin_pi", t)
    step = CStep((out / "lugre_mbnn.h").read_text(), (out / "lugre_mbnn.c").read_text(), tmp_path / "cc")
    ours = indices(t, cmd.v, run_closed_loop_external(loop(), cmd.v, cmd.a, cmd.x, step).v[0], (0.0, 0.5))
    for key in ("emax", "erms"):
        assert ours[key] == pytest.approx(cell[key], rel=1e-9), (key, ours[key], cell[key])
    default = spec_for(tuple(load_model(rep / f"selected_{n}.pt") for n in ("start", "reverse")), "time")
    old = CStep(c_header(default), c_source(default), tmp_path / "cc_default")
    theirs = indices(t, cmd.v, run_closed_loop_external(loop(), cmd.v, cmd.a, cmd.x, old).v[0], (0.0, 0.5))
    assert theirs["erms"] != pytest.approx(cell["erms"], rel=1e-6)


# --- one network trained on a log ------------------------------------------------------------------------------

EMPS = ROOT.parent / "shared" / "data" / "emps" / "DATA_EMPS.mat"
needs_emps = pytest.mark.skipif(not EMPS.is_file(), reason="the EMPS record is not in ../shared/data/emps")


def emps_record():
    """The EMPS log as data=emps loads it (SI): the learner's velocity v (m/s), the encoder position q (m), t (s)."""
    from omegaconf import OmegaConf

    from lugre_torch.learning.data import DataConfig, load_log

    cfg = OmegaConf.merge(OmegaConf.structured(DataConfig), OmegaConf.load(ROOT / "configs" / "data" / "emps.yaml"))
    return load_log(OmegaConf.to_object(cfg))


def check_network_export(out: Path, checkpoint: Path, tmp_path: Path) -> None:
    """export.py checkpoint=: the C (strict C99) and the ONNX step equal the torch model on the whole record to
    1e-9; the timing harness of the pair's benchmark runs it (its force sums are the step's)."""
    from lugre_torch.bench.export import c_step_timings
    from lugre_torch.deploy import NETWORK

    log = emps_record()
    info = json.loads((out / "export.json").read_text())
    assert info["blend"] == NETWORK and info["dt_s"] == log.dt == 1e-3 and info["sample_rate_hz"] == 1000.0
    assert list(info["checkpoints"]) == ["network"] and info["networks"]["network"]["inputs"] == ["direction", "position"]
    assert info["record"]["sha256"] == hashlib.sha256(EMPS.read_bytes()).hexdigest()
    assert info["c"]["functions"][-1] == "double lugre_mbnn_step(lugre_mbnn_state *s, double v_meas, double x_meas, double t)"
    model = load_model(checkpoint)
    with torch.no_grad():
        ref = model(torch.tensor(log.v), x_meas=torch.tensor(log.q))[0].numpy()
    assert np.abs(ref).max() > 10.0  # N: the EMPS friction (Coulomb about 20 N)
    assert np.abs(ref).max() < info["blend_parameters"]["estimate_limit_N"]  # the clip does not act on the record
    step = CStep((out / "lugre_mbnn.h").read_text(), (out / "lugre_mbnn.c").read_text(), tmp_path / "cc", position=True)
    t = log.t - log.t[0]
    f = step.run(log.v, t, log.q)
    assert rel_err(f, ref) < 1e-9, rel_err(f, ref)
    o = onnx_run((out / "lugre_mbnn.onnx").read_bytes(), NETWORK, log.v, t, log.q)
    assert rel_err(o, ref) < 1e-9, rel_err(o, ref)
    from lugre_torch.experiments.export import ExportConfig, build

    spec, _ = build(ExportConfig(checkpoint=str(checkpoint)))
    timed = c_step_timings(spec, log.v, log.q, len(log.v), tmp_path / "bench")
    assert timed["step_ns"].size == len(log.v) and (timed["step_ns"] > 0).all()
    np.testing.assert_allclose(timed["force_sums"], [f.sum()] * 2, rtol=0, atol=1e-12 * np.abs(f).sum())


@needs_onnx
@needs_cc
@needs_emps
def test_export_one_network_of_a_log(tmp_path):
    """A region=all network at the record's 1 kHz with the inputs direction and position, as a run on EMPS saves it."""
    log = {"path": str(EMPS), "sha256": hashlib.sha256(EMPS.read_bytes()).hexdigest(), "dt": 1e-3, "offset": -3.0}
    ck = make_checkpoint(tmp_path / "log" / "checkpoint.pt", "all", 5, dt=1e-3, log=log,
                         inputs=["direction", "position"], x_scale=0.25, hidden_additive=20)
    out = tmp_path / "export"
    proc = run_script("export.py", f"checkpoint={ck}", f"hydra.run.dir={out}")
    assert proc.returncode == 0, proc.stderr
    check_network_export(out, ck, tmp_path)


@needs_onnx
@needs_cc
@needs_emps
@pytest.mark.slow
def test_export_one_network_trained_on_emps(tmp_path):
    """scripts/train.py data=emps region=all (one epoch, the direction and position inputs), then export.py
    checkpoint=: C and ONNX equal the trained torch model on the record."""
    train = tmp_path / "train"
    proc = run_script("train.py", "data=emps", "region=all", "region.max_epochs=1", "data.model_candidates=[]",
                      "model.inputs=[direction,position]", "model.x_scale=0.25", "model.hidden_additive=20",
                      "tensorboard=false", f"hydra.run.dir={train}")
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "export"
    proc = run_script("export.py", f"checkpoint={train / 'checkpoint.pt'}", f"hydra.run.dir={out}")
    assert proc.returncode == 0, proc.stderr
    check_network_export(out, train / "checkpoint.pt", tmp_path)
