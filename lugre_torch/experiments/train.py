"""The body of ``scripts/train.py``: ``learning.fit`` plus the run directory's files.

Writes into the Hydra run directory: checkpoint.pt (by ``fit``), metrics.json,
cost.png, friction_heldout.png and TensorBoard events under tb/ (the scalars
per epoch, and under tb/hparams the run's hyperparameters with its final
metrics for TensorBoard's HParams tab: ``tensorboard --logdir SWEEP_DIR``
compares every job of a sweep).
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import asdict
from pathlib import Path

import torch
from omegaconf import OmegaConf

from ..files import write_text
from ..learning.checkpoint import CHECKPOINT
from ..learning.fit import TrainConfig, fit
from ..learning.objective import floor_cost, nominal_response


def hparams(cfg: TrainConfig) -> dict:
    """The run's hyperparameters as HParams wants them (str, bool, int or float; lists as str)."""
    out: dict = {"seed": cfg.seed, "method": cfg.method, "threads": cfg.threads or 0}
    for prefix, sub in (("region", cfg.region), ("model", cfg.model), ("optim", cfg.optim)):
        for key, val in asdict(sub).items():
            if isinstance(val, (bool, int, float, str)):
                out[f"{prefix}.{key}"] = val
            elif val is None:
                out[f"{prefix}.{key}"] = "null"
            elif isinstance(val, (list, tuple)) and all(isinstance(v, (int, float, str)) for v in val):
                out[f"{prefix}.{key}"] = str(list(val))
    return out


def main(cfg: TrainConfig, out: Path, raw_cfg=None) -> int:
    """Train, then write metrics.json and the figures; 3 if the cost became non-finite."""
    t_start = time.time()
    slurm = os.environ.get("SLURM_CPUS_PER_TASK", "")
    threads = cfg.threads or (int(slurm) if slurm.isdigit() else 0)  # null in a SLURM job: its cpus_per_task
    if threads:
        torch.set_num_threads(threads)
    cfg_dict = OmegaConf.to_container(raw_cfg, resolve=True) if raw_cfg is not None else asdict(cfg)
    tb: dict = {}  # the SummaryWriter, made at the first epoch: bad input leaves no tb/ behind

    def writer(first_epoch: int | None = None):
        if "w" not in tb:
            from torch.utils.tensorboard import SummaryWriter

            tb["w"] = SummaryWriter(str(out / "tb"), purge_step=first_epoch if cfg.resume else None)
        return tb["w"]

    def log(epoch: int, values: dict) -> None:
        for key, val in values.items():
            writer(epoch).add_scalar(f"train/{key}", val, epoch)

    try:
        result = fit(cfg, out, cfg_dict, log if cfg.tensorboard else None)
        if result.stop_reason == "diverged":
            h = result.history
            print(f"error: training diverged at epoch {h['diverged_epoch']}: the cost is {h['diverged_cost']}; the "
                  f"last finite checkpoint (epoch {result.epochs}) is kept in {out / CHECKPOINT}", flush=True)
            return 3
        history, epochs, nominal, heldout = result.history, result.epochs, result.nominal, result.heldout
        from .plots import plot_cost, plot_friction_estimate

        plot_cost(history, cfg.region.threshold, out / "cost.png", f"LuGre MBNN, region '{cfg.region.name}'")
        with torch.no_grad():
            _, f_hat = nominal_response(result.model, nominal, heldout, cfg.method)
        fig = plot_friction_estimate(heldout, f_hat, cfg.plant.dt, out / "friction_heldout.png")
        if cfg.tensorboard:
            writer().add_figure("heldout/friction", fig, epochs)
            writer().add_hparams(hparams(cfg), {
                "hparam/cost": history["cost"][-1] if history["cost"] else history.get("initial_cost"),
                "hparam/heldout_cost": history["heldout_cost"][-1] if history["heldout_cost"] else float("nan"),
                "hparam/epochs": epochs, "hparam/converged": float(result.converged)}, run_name="hparams")
    finally:
        if "w" in tb:
            tb["w"].close()
    init_report = result.init_report
    metrics = {
        "region": cfg.region.name,
        "cost": history["cost"][-1] if history["cost"] else history.get("initial_cost"),
        "heldout_cost": history["heldout_cost"][-1] if history["heldout_cost"] else None,
        "initial_cost": history.get("initial_cost"),
        "threshold": cfg.region.threshold,
        "epochs": epochs,
        "converged": result.converged,
        "stop_reason": result.stop_reason,
        "wall_time_s": result.earlier_s + time.time() - t_start,  # summed over resumes
        "torch_threads": torch.get_num_threads(),  # intra-op threads it ran with (threads, or torch's default)
        "optimizer": cfg.optim.name,
        "init": cfg.model.init,
        "residual": cfg.model.residual,
        "nominal_sensor": cfg.region.nominal_sensor,
        # the cost if the learner knew the simulated plant exactly (objective.floor_cost)
        "floor_cost": floor_cost(cfg.plant.simulated_stage, result.train.to("cpu"), cfg.plant.dt),
        "nominal_plant": {"J": nominal.J, "B": nominal.B},  # what the cost ran through (kg, N s/m)
        **({"identified_lugre": init_report["identified"],
            "cost_identified_analytic": init_report["cost_identified_params"]} if init_report else {}),
        "hidden": list(cfg.model.sizes()),
        "units": "cost, heldout_cost, initial_cost, floor_cost, threshold: (mm/s)^2, eq 25 averaged over the window",
    }
    write_text(out / "metrics.json", json.dumps(metrics, indent=2))
    print(f"region {cfg.region.name}: E = {metrics['cost']:.4g} (mm/s)^2, held-out {metrics['heldout_cost']:.4g}, "
          f"{epochs} epochs, converged={result.converged} ({result.stop_reason}), {metrics['wall_time_s']:.0f} s -> {out}")
    return 0
