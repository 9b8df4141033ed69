"""Two closed-loop objectives for a realistic run's start network, scored on reproduce's validation set
(docs/results.md, ``plant=realistic``; run from the repository root):

    python docs/closed_loop_rounds.py RUN_DIR   # RUN_DIR: a ``python scripts/reproduce.py plant=realistic
                                                # training.tracking_rounds=0`` run (its chosen pair: eq 25's round)

Each objective retrains the inputs variant's start network of RUN_DIR with Adam, from the network before the
round (inputs_train_start, beside inputs_train_reverse) and from the chosen one (selected_start.pt, beside
selected_reverse.pt), and scores the pair after each stage with reproduce's validation set (its default cases, 8
encoder phases, the state blend at BlendConfig's defaults): the mean of E / E_none and the paired difference to
the stage's start with its 95 % t-interval. The chosen pair's own score is printed beside the run's
(summary.json ``validation_scores.mbnn``): equal when the set is the run's. The reversal network is held.

``simulation``: the network as the plant's friction. The twin is the learner's loop of ``physics.loop``: the
nominal rigid body J dv/dt = u - B v - F (exact zero-order hold over each sample), its encoder (the count grid,
gradients passed straight through), the alpha-beta filter, PI velocity + P position loop + feedforward, and the
record's own compensation replayed; F is the network on the twin's v_meas (as eq 25 reads it). The twin restarts
every 12.5 ms for 25 ms from the record's state (x = x_meas, v = v_meas, the filter on the sample before, the
integrator from the recorded force, z from the network over the record). Cost, (mm/s)^2:
    E = 1/2 mean((v_meas,twin - v_meas)^2 + ((u_twin - u) / Kp)^2)
over region=start's 16 training commands recorded without compensation and with the pair in the loop (32
records); 40 epochs at learning rate 3e-5, full batch.

``tracking``: the compensated loop's own velocity error. The 16 commands are recorded with the pair in the loop;
the twin is that record with the loop linearized about it: the deviations dx, dv of the rigid body, the filter and
the PI + P loop are driven by the change of the start network's share of the compensation, (1 - r) (F_theta -
F_theta0), r the recorded blend, F_theta0 the network the round started from on the twin's v_meas. So the stage's
friction is taken to respond to the changed motion as F_theta0 says (holding it as recorded leaves the network's
sigma1 v, ~1.8e4 N s/m against the loop's Kp of ~2.3e2, as an unstable positive feedback). Cost:
    E = 1/2 mean((v_ref - v_meas - dv_meas)^2)   (mm/s)^2, over the first 0.5 s.
Rounds of 5 Adam steps, re-recorded after each, at learning rates 3e-6 and 1e-5.

The same residuals to first order in the network, fitted by Levenberg-Marquardt, are what reproduce's
``training.tracking_rounds`` run (``lugre_torch/learning/tracking.py``).
"""
from __future__ import annotations

import copy
import json
import math
import sys
from pathlib import Path

import numpy as np
import torch


def main(run: Path) -> None:
    from scipy import stats

    import lugre_torch as lt
    from lugre_torch.experiments.baselines import BlendConfig, mbnn_compensator
    from lugre_torch.experiments.compensate import PhaseConfig
    from lugre_torch.experiments.selection import SelectionConfig, Validator
    from lugre_torch.learning.mbnn import pair_arrays
    from lugre_torch.learning.records import RegionConfig, sample_commands
    from lugre_torch.physics import layout as L
    from lugre_torch.physics.loop import run_closed_loop

    torch.set_num_threads(2)
    plant = lt.PlantConfig.preset("realistic")
    loop = plant.loop(lt.Sensors(), lt.Controller())
    comp = mbnn_compensator("mbnn_state", BlendConfig(default="state"), plant)
    region = RegionConfig.preset("start")
    cmds, _ = sample_commands(region, loop.dt, region.n_train, region.seed)
    V, A, X = (np.stack([getattr(c, k) for c in cmds]) for k in "vax")
    t64 = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float64)  # noqa: E731
    c = loop.controller_vector()
    KP, KI, KX, FFJ, FFB, AL, BE, BLU = (float(c[i]) for i in (L.C_KP, L.C_KI, L.C_KX, L.C_FFJ, L.C_FFB, L.C_ALPHA,
                                                                L.C_BETA, L.C_BLU))
    J, B, dt = plant.nominal.J, plant.nominal.B, plant.dt
    ea = math.exp(-B * dt / J)
    eb, cx = (1 - ea) / B, J / B * (1 - ea)  # v' = ea v + eb w, x' = x + cx v + (dt - cx) / B w
    validator = Validator(SelectionConfig(), plant, lt.Sensors(), lt.Controller(), PhaseConfig())

    def score(start, reverse):
        s, ph = validator.scores({"m": (comp, pair_arrays(start, reverse))}, by_phase=True)
        return s["m"], np.array(ph["m"])

    def versus(ph, ref):
        d = ph - ref
        return f"{d.mean():+.4f} +- {stats.t.ppf(0.975, d.size - 1) * d.std(ddof=1) / math.sqrt(d.size):.4f}"

    def record(start, reverse, compensated):
        res = run_closed_loop(loop, V, A, X, [comp] * len(cmds) if compensated else None,
                              pair_arrays(start, reverse) if compensated else None)
        return dict(v_ref=t64(V), a_ref=t64(A), x_ref=t64(X), u=t64(res.u), vm=t64(res.v_meas), xm=t64(res.x_meas),
                    comp=t64(res.compensation), r=t64(res.blend))

    def step(model, vm, vprev, vprev2, z, xm):  # the network on v_meas(k), advanced by its lead, as the loop runs it
        lead = model.cfg.input_lead
        return model.step(vm + lead * (vm - vprev), vprev + lead * (vprev - vprev2), z,
                          xm if model.cfg.needs_position else None)

    def simulation_cost(model, d, seg=50):
        ks = list(range(2, d["u"].shape[1] - seg + 1, seg // 2))
        rows = lambda key, j: torch.cat([d[key][:, k + j] for k in ks])  # noqa: E731
        _, zr = model(d["vm"], x_meas=d["xm"] if model.cfg.needs_position else None)
        x, v, xh, vh = rows("xm", 0), rows("vm", 0), rows("xm", -1), rows("vm", -1)
        e = rows("v_ref", -1) + KX * (rows("x_ref", -1) - xh) - vh
        integ = rows("u", -1) - KP * e - FFJ * rows("a_ref", -1) - FFB * rows("v_ref", -1) - rows("comp", -1)
        z, vprev, vprev2 = torch.cat([zr[:, k - 1] for k in ks]), vh, rows("vm", -2)
        err = []
        for j in range(seg):
            xm = x + (BLU * torch.floor(x / BLU) - x).detach()
            xp = xh + dt * vh
            xh, vh = xp + AL * (xm - xp), vh + BE / dt * (xm - xp)
            e = rows("v_ref", j) + KX * (rows("x_ref", j) - xh) - vh
            integ = integ + KI * dt * e
            u = KP * e + integ + FFJ * rows("a_ref", j) + FFB * rows("v_ref", j) + rows("comp", j)
            F, z = step(model, vh, vprev, vprev2, z, xm)
            vprev2, vprev = vprev, vh
            err += [(vh - rows("vm", j)).pow(2) + ((u - rows("u", j)) / KP).pow(2)]
            w = u - F
            x, v = x + cx * v + (dt - cx) / B * w, ea * v + eb * w
        return 0.5e6 * torch.stack(err).mean()

    def tracking_cost(model, frozen, d, n):
        dx = dv = dxh = dvh = dint = torch.zeros(V.shape[0], dtype=torch.float64)
        z, zf, err = torch.zeros_like(dx), torch.zeros_like(dx), []
        vprev = vprev2 = d["vm"][:, 0]
        for k in range(n):
            if k:
                xp = dxh + dt * dvh
                dxh, dvh = xp + AL * (dx - xp), dvh + BE / dt * (dx - xp)
            vm = d["vm"][:, k] + dvh
            if k == 0:
                vprev = vprev2 = vm
            de = -KX * dxh - dvh
            dint = dint + KI * dt * de
            F, z = step(model, vm, vprev, vprev2, z, d["xm"][:, k] + dx)
            with torch.no_grad():
                Ff, zf = step(frozen, vm, vprev, vprev2, zf, d["xm"][:, k] + dx)
            vprev2, vprev = vprev, vm
            du = KP * de + dint + (1 - d["r"][:, k]) * (F - Ff)
            err.append(d["v_ref"][:, k] - vm)
            dx, dv = dx + cx * dv + (dt - cx) / B * du, ea * dv + eb * du
        return 0.5e6 * torch.stack(err).pow(2).mean()

    pairs = {"before the round (inputs_train_*)": (lt.load_model(run / "inputs_train_start" / "checkpoint.pt"),
                                                   lt.load_model(run / "inputs_train_reverse" / "checkpoint.pt")),
             "chosen (selected_*.pt)": (lt.load_model(run / "selected_start.pt"),
                                        lt.load_model(run / "selected_reverse.pt"))}
    n = int(round(0.5 / dt))  # the tracking cost's samples
    own = json.loads((run / "summary.json").read_text())["validation_scores"]["mbnn"]
    print("| objective | from | setting | validation score after each stage (paired difference to the start) |")
    print("|---|---|---|---|")
    for name, (start0, reverse) in pairs.items():
        s0, ph0 = score(start0, reverse)
        note = f" (the run's: {own:.4f})" if name.startswith("chosen") else ""
        model = copy.deepcopy(start0)
        data = [record(start0, reverse, False), record(start0, reverse, True)]
        data = {k: torch.cat([d[k] for d in data]) for k in data[0]}
        opt = torch.optim.Adam(model.parameters(), lr=3e-5)
        with torch.no_grad():
            cells = [f"epoch 0: {s0:.4f}{note}, E {float(simulation_cost(model, data)):.3f}"]
        for epoch in range(1, 41):
            opt.zero_grad()
            loss = simulation_cost(model, data)
            loss.backward()
            opt.step()
            if epoch in (5, 10, 20, 40):
                s, ph = score(model, reverse)
                with torch.no_grad():
                    cells.append(f"epoch {epoch}: {s:.4f} ({versus(ph, ph0)}), E {float(simulation_cost(model, data)):.3f}")
        print(f"| simulation | {name} | 40 epochs, lr 3e-5 | {'; '.join(cells)} |", flush=True)
        for lr in (3e-6, 1e-5):
            model = copy.deepcopy(start0)
            opt = torch.optim.Adam(model.parameters(), lr=lr)
            cells = [f"round 0: {s0:.4f}"]
            for rnd in (1, 2):
                d, frozen = record(model, reverse, True), copy.deepcopy(model)
                with torch.no_grad():
                    e0 = float(tracking_cost(model, frozen, d, n))
                for _ in range(5):
                    opt.zero_grad()
                    loss = tracking_cost(model, frozen, d, n)
                    loss.backward()
                    opt.step()
                with torch.no_grad():
                    e1 = float(tracking_cost(model, frozen, d, n))
                s, ph = score(model, reverse)
                cells.append(f"round {rnd}: {s:.4f} ({versus(ph, ph0)}), E {e0:.3f} -> {e1:.3f}")
            print(f"| tracking | {name} | 2 rounds of 5 steps, lr {lr:g} | {'; '.join(cells)} |", flush=True)


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit("usage: python docs/closed_loop_rounds.py RUN_DIR (a reproduce.py plant=realistic run)")
    run_dir = Path(sys.argv[1])
    if not (run_dir / "summary.json").is_file():
        print(f"error: RUN_DIR: no summary.json in {run_dir} (a reproduce.py plant=realistic run directory)",
              file=sys.stderr)
        raise SystemExit(2)
    main(run_dir)
