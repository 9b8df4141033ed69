"""Speed of the exported compensator step (``scripts/benchmark.py``, section ``export``), side by side.

- export_c_step_ns_median, export_c_step_ns_p99: the generated C ``lugre_mbnn_step`` (both networks
  and the time blend, compiled ``cc -std=c99 -O2``) called ``c_calls`` times in a C loop over a
  recorded closed-loop v_meas (reset at the start of each pass), each call bracketed by
  ``clock_gettime(CLOCK_MONOTONIC)``: the per-call figures include one timer read
  (``export_c_timer_ns_median``, measured apart, is that cost); export_c_step_ns_mean is the whole
  loop's time over its calls without per-call timers;
- export_onnx_step_us: one ``InferenceSession.run`` of ``lugre_mbnn.onnx`` (one thread), median;
- torch_step_us: one eager ``LuGreMBNN.step`` (one network, no autograd), median; the C and ONNX
  steps compute two networks and the blend;
- export_network_c_step_ns_median, _p99, _mean and export_network_onnx_step_us: the same harness and runs
  for the export of one network alone (``scripts/export.py checkpoint=PATH``) shaped as the model chosen on
  the EMPS log (``configs/data/emps.yaml``: inputs direction and position, ``hidden`` neurons per net, a
  20-neuron additive net, 1 kHz), fed the same recorded v_meas and its encoder position x_meas.

The 2 kHz loop's sample budget is 500 us (the 1 kHz log's: 1000 us). The networks are the default MBNN
(``hidden`` neurons per net, residual, input lead 0.5) with small random corrections; a step's cost depends
on the sizes, not on the trained values. Work files go to a temporary folder inside the run directory,
removed after.
"""
from __future__ import annotations

import importlib.util
import shutil
import statistics
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError, require
from ..physics.commands import CommandConfig, make_command, time_grid
from ..physics.loop import Loop, PlantConfig, run_closed_loop

# the issue's targets; each figure must be at most its target
TARGETS_AT_MOST = {"export_c_step_ns_median": 1000.0, "export_c_step_ns_p99": 5000.0, "export_onnx_step_us": 50.0}
ISSUE_CALLS = 1_000_000

HARNESS_TEMPLATE = r"""
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "lugre_mbnn.h"

static long long ns_between(const struct timespec *a, const struct timespec *b)
{
    return (long long)(b->tv_sec - a->tv_sec) * 1000000000LL + (b->tv_nsec - a->tv_nsec);
}

/* usage: harness V_MEAS_FILE X_MEAS_FILE N_SAMPLES CALLS OUT_FILE (float64 files; x_meas is read always and
   passed when the step takes it); writes CALLS int64 ns, then the timer's CALLS, then the untimed loop's total
   ns; prints the sum of the timed calls' forces, then that of the untimed calls' */
int main(int argc, char **argv)
{
    FILE *f;
    long n, calls, i;
    double *v, *x, sink = 0.0, sink2 = 0.0;
    long long *ns;
    lugre_mbnn_state s;
    struct timespec a, b;
    if (argc != 6) return 2;
    n = atol(argv[3]);
    calls = atol(argv[4]);
    v = malloc(sizeof(double) * n);
    x = malloc(sizeof(double) * n);
    ns = malloc(sizeof(long long) * (2 * calls + 1));
    if (!v || !x || !ns) return 3;
    f = fopen(argv[1], "rb");
    if (!f || fread(v, sizeof(double), n, f) != (size_t)n) return 4;
    fclose(f);
    f = fopen(argv[2], "rb");
    if (!f || fread(x, sizeof(double), n, f) != (size_t)n) return 4;
    fclose(f);
    (void)x;
    lugre_mbnn_init(&s);
    for (i = 0; i < calls; ++i) {
        long k = i % n;
        if (k == 0) lugre_mbnn_reset(&s);
        clock_gettime(CLOCK_MONOTONIC, &a);
        sink += STEP_CALL;
        clock_gettime(CLOCK_MONOTONIC, &b);
        ns[i] = ns_between(&a, &b);
    }
    for (i = 0; i < calls; ++i) {  /* the timer alone */
        clock_gettime(CLOCK_MONOTONIC, &a);
        clock_gettime(CLOCK_MONOTONIC, &b);
        ns[calls + i] = ns_between(&a, &b);
    }
    lugre_mbnn_reset(&s);
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (i = 0; i < calls; ++i) {
        long k = i % n;
        if (k == 0) lugre_mbnn_reset(&s);
        sink2 += STEP_CALL;
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    ns[2 * calls] = ns_between(&a, &b);
    f = fopen(argv[5], "wb");
    if (!f || fwrite(ns, sizeof(long long), 2 * calls + 1, f) != (size_t)(2 * calls + 1)) return 5;
    fclose(f);
    printf("%.17g %.17g\n", sink, sink2);  /* keeps the calls */
    free(v);
    free(x);
    free(ns);
    return 0;
}
"""


def harness_source(position: bool) -> str:
    """The timing harness for a step with (``position``) or without the encoder position input x_meas."""
    call = "lugre_mbnn_step(&s, v[k], x[k], k * LUGRE_MBNN_DT)" if position else "lugre_mbnn_step(&s, v[k], k * LUGRE_MBNN_DT)"
    return HARNESS_TEMPLATE.replace("STEP_CALL", call)


def c_step_timings(spec, v_meas: np.ndarray, x_meas: np.ndarray, calls: int, work: Path) -> dict:
    """The generated C of ``spec`` compiled with the harness (``cc -std=c99 -O2``) and run for ``calls`` calls over
    the record (reset at each pass): {"step_ns", "timer_ns" (int64 arrays of ``calls``), "loop_total_ns",
    "force_sums" (the timed and the untimed calls' sums of forces, N)}."""
    from ..deploy import c_header, c_source

    work.mkdir(parents=True, exist_ok=True)
    (work / "lugre_mbnn.h").write_text(c_header(spec))
    (work / "lugre_mbnn.c").write_text(c_source(spec))
    (work / "harness.c").write_text(harness_source(spec.needs_position))
    exe = work / "harness"
    subprocess.run(["cc", "-std=c99", "-O2", "-D_POSIX_C_SOURCE=199309L", "-o", str(exe), str(work / "harness.c"),
                    str(work / "lugre_mbnn.c"), "-lm"], check=True, capture_output=True)
    np.asarray(v_meas, dtype=np.float64).tofile(work / "v_meas.bin")
    np.asarray(x_meas, dtype=np.float64).tofile(work / "x_meas.bin")
    proc = subprocess.run([str(exe), str(work / "v_meas.bin"), str(work / "x_meas.bin"), str(len(v_meas)), str(calls),
                           str(work / "ns.bin")], check=True, capture_output=True, text=True)
    ns = np.fromfile(work / "ns.bin", dtype=np.int64)
    return {"step_ns": ns[:calls], "timer_ns": ns[calls:2 * calls], "loop_total_ns": float(ns[2 * calls]),
            "force_sums": [float(w) for w in proc.stdout.split()]}


def onnx_step_timings(spec, v_meas: np.ndarray, x_meas: np.ndarray, calls: int, warmup: int = 200) -> dict:
    """One-thread onnxruntime runs of ``spec``'s graph, the state fed back as a controller would: the median, min
    and p99 of ``calls`` timed runs (s) after ``warmup`` untimed ones."""
    import onnxruntime as ort

    from ..deploy import onnx_model

    so = ort.SessionOptions()
    so.intra_op_num_threads = so.inter_op_num_threads = 1
    sess = ort.InferenceSession(onnx_model(spec).SerializeToString(), so, providers=["CPUExecutionProvider"])
    names = [o.name for o in sess.get_outputs()]
    vm = np.asarray(v_meas, dtype=np.float64)
    state = {"v_prev": np.array([vm[0], vm[0]]), "z": np.zeros(len(spec.slots))}
    runs = []
    for i in range(warmup + calls):
        k = i % len(vm)
        feeds = {"v_meas": np.array([vm[k]]), "t": np.array([k * spec.dt]), **state}
        if spec.needs_position:
            feeds["x_meas"] = np.array([x_meas[k]])
        t0 = time.perf_counter()
        o = sess.run(None, feeds)
        dt_run = time.perf_counter() - t0
        o = dict(zip(names, o))
        state = {"v_prev": o["v_prev_next"], "z": o["z_next"]}
        if i >= warmup:
            runs.append(dt_run)
    return {"median": statistics.median(runs), "min": min(runs), "p99": float(np.percentile(runs, 99)),
            "calls": len(runs)}


@dataclass
class ExportBenchConfig:
    enabled: bool = True  # time the exported C and ONNX steps (needs cc, onnx, onnxruntime)
    c_calls: int = ISSUE_CALLS  # calls of the C step, each timed
    onnx_calls: int = 20000  # timed onnxruntime runs (after 200 untimed)
    torch_calls: int = 2000  # timed eager LuGreMBNN.step calls (after 50 untimed)
    hidden: int = 10  # neurons per net of both networks

    def validate(self, path: str = "export") -> "ExportBenchConfig":
        for name in ("c_calls", "onnx_calls", "torch_calls", "hidden"):
            require(getattr(self, name) >= 1, f"{path}.{name}", "an integer >= 1", getattr(self, name))
        if self.enabled:
            require(shutil.which("cc") is not None, f"{path}.enabled",
                    "false on a machine without a C compiler 'cc'", self.enabled)
            if importlib.util.find_spec("onnx") is None or importlib.util.find_spec("onnxruntime") is None:
                raise ConfigError(f"{path}.enabled: needs onnx and onnxruntime (pip install -e '.[export]'), "
                                  "or export.enabled=false")
        return self


def _models(plant: PlantConfig, hidden: int, seed: int):
    import torch

    from ..learning.mbnn import LuGreMBNN, MBNNConfig

    out = []
    for i, stribeck in enumerate((True, False)):
        m = LuGreMBNN(MBNNConfig(hidden=hidden), plant.nominal.friction, plant.dt, stribeck)
        g = torch.Generator().manual_seed(seed + i)
        with torch.no_grad():  # small corrections to the nominal prior, every output weight nonzero
            for net in (m.theta_nn, m.varphi_nn, m.phi_nn):
                w = net.output_layer.weight
                w.copy_(1e-3 * torch.randn(w.shape, generator=g, dtype=w.dtype))
        out.append(m)
    return out


def _percentiles(x: np.ndarray) -> dict:
    return {"median": float(np.median(x)), "p90": float(np.percentile(x, 90)), "p99": float(np.percentile(x, 99)),
            "p999": float(np.percentile(x, 99.9)), "min": float(x.min()), "max": float(x.max()),
            "mean": float(x.mean()), "calls": int(x.size)}


def _network_model(plant: PlantConfig, hidden: int, seed: int):
    """One network shaped as the model chosen on the EMPS log (inputs direction and position over a 0.25 m
    stroke, a 20-neuron additive net, no Stribeck term, 1 kHz), with small random corrections."""
    import torch

    from ..learning.mbnn import LuGreMBNN, MBNNConfig

    cfg = MBNNConfig(hidden=hidden, inputs=["direction", "position"], x_scale=0.25, hidden_additive=20)
    m = LuGreMBNN(cfg, plant.nominal.friction, NETWORK_DT, False)
    g = torch.Generator().manual_seed(seed + 7)
    with torch.no_grad():
        for net in (m.theta_nn, m.varphi_nn, m.phi_nn):
            w = net.output_layer.weight
            w.copy_(1e-3 * torch.randn(w.shape, generator=g, dtype=w.dtype))
        for p in (m.a_nn.linear.weight, m.a_nn.output_layer.weight):
            p.copy_(0.05 * torch.randn(p.shape, generator=g, dtype=p.dtype))
    return m


NETWORK_DT = 1e-3  # s, the EMPS record's sample time


def export_timings(cfg: ExportBenchConfig, plant: PlantConfig, loop: Loop, command: CommandConfig, out: Path,
                   seed: int = 0):
    """(timings, sizes, figures, targets) of the exported step; see the module docstring."""
    import torch

    from ..deploy import NETWORK, StepSpec, single_arrays
    from ..learning.mbnn import pair_arrays
    from ..physics.loop import Compensator
    from ..experiments.baselines import BlendParams, mbnn_compensator

    start, reverse = _models(plant, cfg.hidden, seed)
    spec = StepSpec(pair_arrays(start, reverse), "time", mbnn_compensator("mbnn_time", BlendParams(), plant), plant.dt)
    one = _network_model(plant, cfg.hidden, seed)
    single = StepSpec(single_arrays(one.export(), 0), NETWORK,
                      Compensator("mbnn_start", estimate_limit=3.0 * plant.nominal.friction.Fs), NETWORK_DT)
    t = time_grid(command.duration, loop.dt)
    cmd = make_command(command.name, t, command.amplitude_mm_s, command.rate, command.frequency_hz, command.start_time)
    res = run_closed_loop(loop, cmd.v, cmd.a, cmd.x, [spec.compensator], spec.arrays)
    vm, xm = res.v_meas[0], res.x_meas[0]
    print(f"export: C step over {cfg.c_calls} calls ({len(vm)}-sample recorded v_meas, reset each pass), "
          f"ONNX {cfg.onnx_calls}, torch {cfg.torch_calls}; the pair, then one network of the log's shape", flush=True)
    timings: dict = {}
    with tempfile.TemporaryDirectory(prefix=".bench_export_", dir=out) as tmp:
        pair_c = c_step_timings(spec, vm, xm, cfg.c_calls, Path(tmp) / "pair")
        single_c = c_step_timings(single, vm, xm, cfg.c_calls, Path(tmp) / "network")
    calls = cfg.c_calls
    for prefix, c in (("export_c", pair_c), ("export_network_c", single_c)):
        timings[f"{prefix}_step_ns"] = _percentiles(c["step_ns"].astype(float))
        timings[f"{prefix}_timer_ns"] = _percentiles(c["timer_ns"].astype(float))
        timings[f"{prefix}_loop_total_ns"] = c["loop_total_ns"]
    timings["export_onnx_step"] = onnx_step_timings(spec, vm, xm, cfg.onnx_calls)
    timings["export_network_onnx_step"] = onnx_step_timings(single, vm, xm, cfg.onnx_calls)
    # eager torch, one network per call
    v = torch.tensor(vm, dtype=torch.float64)
    runs, z = [], torch.zeros((), dtype=torch.float64)
    with torch.no_grad():
        for i in range(50 + cfg.torch_calls):
            k = i % len(vm)
            a, b = v[k], v[k - 1] if k else v[0]
            t0 = time.perf_counter()
            _, z = start.step(a, b, z)
            dt_run = time.perf_counter() - t0
            if i >= 50:
                runs.append(dt_run)
    timings["torch_step"] = {"median": statistics.median(runs), "min": min(runs), "calls": len(runs)}
    figures = figures_from(timings)
    sizes = {"export_hidden": cfg.hidden, "export_networks": 2, "export_blend": "time", "export_c_calls": calls,
             "export_v_meas_samples": len(vm), "export_onnx_calls": cfg.onnx_calls,
             "export_torch_calls": cfg.torch_calls, "export_c_compiler": _cc_version(),
             "sample_budget_us": 1e6 * loop.dt, "export_network_inputs": list(one.cfg.inputs),
             "export_network_hidden_additive": one.cfg.hidden_additive, "export_network_dt_s": NETWORK_DT}
    at_sizes = calls == ISSUE_CALLS
    targets = {name: {"target": goal, "figure": name, "value": figures[name], "met": bool(figures[name] <= goal),
                      "at_most": True, "at_issue_sizes": at_sizes if name.startswith("export_c") else True}
               for name, goal in TARGETS_AT_MOST.items()}
    return timings, sizes, figures, targets


def figures_from(timings: dict) -> dict:
    c, n = timings["export_c_step_ns"], timings["export_network_c_step_ns"]
    return {
        "export_c_step_ns_median": c["median"],
        "export_c_step_ns_p99": c["p99"],
        "export_c_step_ns_mean": timings["export_c_loop_total_ns"] / c["calls"],
        "export_c_timer_ns_median": timings["export_c_timer_ns"]["median"],
        "export_onnx_step_us": 1e6 * timings["export_onnx_step"]["median"],
        "torch_step_us": 1e6 * timings["torch_step"]["median"],
        "export_network_c_step_ns_median": n["median"],
        "export_network_c_step_ns_p99": n["p99"],
        "export_network_c_step_ns_mean": timings["export_network_c_loop_total_ns"] / n["calls"],
        "export_network_onnx_step_us": 1e6 * timings["export_network_onnx_step"]["median"],
    }


def _cc_version() -> str:
    try:
        return subprocess.run(["cc", "--version"], capture_output=True, text=True, timeout=10).stdout.splitlines()[0]
    except (OSError, IndexError, subprocess.SubprocessError):
        return "unknown"

