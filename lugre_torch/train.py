"""``scripts/train.py``: train one LuGre MBNN on a region's command set (Fig. 5).

Writes into the Hydra run directory: checkpoint.pt, metrics.json, cost.png,
friction_heldout.png and TensorBoard events under tb/.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import torch
from omegaconf import OmegaConf
from tqdm import tqdm

from .config import PlantConfig
from .control import Controller
from .errors import ConfigError, require
from .mbnn import LuGreMBNN, MBNNConfig
from .params import Stage
from .sensors import Sensors
from .training import (LevenbergMarquardt, OptimConfig, Records, RegionConfig, cost, floor_cost,
                       identify_lugre, nominal_response, record, resolve_device, residual_jacobian)

CHECKPOINT = "checkpoint.pt"


@dataclass
class TrainConfig:
    plant: PlantConfig = field(default_factory=PlantConfig)
    sensors: Sensors = field(default_factory=Sensors)
    controller: Controller = field(default_factory=Controller)
    model: MBNNConfig = field(default_factory=MBNNConfig)
    region: RegionConfig = field(default_factory=RegionConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    seed: int = 0  # network initialization
    device: str = "cpu"  # cpu | cuda | auto
    method: str = "scan"  # scan (fast path) | loop | step (reference)
    resume: bool = False  # continue from checkpoint.pt in the run directory
    checkpoint_every: int = 1  # epochs
    patience: int = 20  # stop when E improved < min_rel_improvement over this many epochs (0: never)
    min_rel_improvement: float = 0.01
    tensorboard: bool = True

    def validate(self) -> "TrainConfig":
        self.region.validate()
        self.model.validate()
        self.optim.validate()
        resolve_device(self.device)
        require(self.method in ("scan", "loop", "step"), "method", "one of 'scan', 'loop', 'step'", self.method)
        self.region.check_sensor_model(self.sensors.estimator)
        require(self.checkpoint_every >= 1, "checkpoint_every", ">= 1", self.checkpoint_every)
        require(self.patience >= 0, "patience", ">= 0", self.patience)
        require(0 <= self.min_rel_improvement < 1, "min_rel_improvement", "in [0, 1)", self.min_rel_improvement)
        self.plant.loop(self.sensors, self.controller)
        return self


def build_model(cfg: TrainConfig, records: Records | None = None) -> tuple[LuGreMBNN, dict]:
    """The MBNN of cfg.model for the region, initialized as cfg.model.init says; and a report.

    'identified' needs the training records: the analytic functions' LuGre
    parameters are re-identified on them (``identify_lugre``). A residual
    model (``model.residual``) keeps those functions as its prior, its nets
    start at zero correction; a plain one fits its nets to them.
    """
    nominal = cfg.plant.nominal.friction
    torch.manual_seed(cfg.seed)
    model = LuGreMBNN(cfg.model, nominal, cfg.plant.dt, cfg.region.stribeck)
    report: dict = {}
    if cfg.model.init == "random":
        model.reset_random(cfg.seed)
        return model, report
    target = nominal
    if cfg.model.init == "identified":
        if records is None:
            raise ValueError("build_model: init 'identified' needs the training records")
        identified, report = identify_lugre(cfg.plant.nominal, records, cfg.plant.dt, cfg.region.stribeck,
                                            input_lead=cfg.model.input_lead, identify_plant=cfg.model.identify_plant)
        target = identified.friction
    if cfg.model.residual:  # the analytic functions stay as the prior; the nets start at zero correction
        model.use_prior(target)
    else:
        with torch.no_grad():
            model.sigma1_gain.fill_(target.sigma1 / nominal.sigma1)
        model.fit_analytic(target, seed=cfg.seed)
    return model, report


def training_plant(cfg: TrainConfig, init_report: dict) -> Stage:
    """The nominal plant the cost runs through: the config's, with J and B re-identified if init did so."""
    return replace(cfg.plant.nominal, **init_report.get("identified_plant", {}))


def load_checkpoint(path: Path, field_name: str = "checkpoint") -> dict:
    """Read a checkpoint written by train.py; ConfigError naming ``field_name`` if it is not one."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{field_name}: no such file {str(path)!r}")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is the same user error
        raise ConfigError(f"{field_name}: {str(path)!r} is not a lugre_torch checkpoint ({type(exc).__name__})") from None
    if not isinstance(ck, dict) or ck.get("format") != "lugre_torch.mbnn/1":
        raise ConfigError(f"{field_name}: {str(path)!r} is not a lugre_torch MBNN checkpoint")
    return ck


def model_from_checkpoint(ck: dict, field_name: str = "checkpoint") -> LuGreMBNN:
    """Rebuild the trained network stored in a checkpoint."""
    from .params import LuGre

    # checkpoints from before model.input_lead existed were trained on v_meas itself
    mcfg = MBNNConfig(**{"input_lead": 0.0, **ck["model"]})
    model = LuGreMBNN(mcfg, LuGre(**ck["nominal_friction"]), ck["dt"], ck["region"] == "start")
    try:
        model.load_state_dict(ck["state_dict"])
    except RuntimeError as exc:
        raise ConfigError(f"{field_name}: weights do not match the model config ({str(exc).splitlines()[0]})") from None
    return model


def _save(path: Path, model, opt, cfg_dict, cfg: TrainConfig, nominal: Stage, epoch: int, history: dict) -> None:
    tmp = path.with_suffix(".tmp")
    torch.save({
        "format": "lugre_torch.mbnn/1", "region": cfg.region.name, "epoch": epoch,
        "state_dict": model.state_dict(), "optimizer": opt.state_dict(), "history": history,
        "config": cfg_dict, "model": asdict(cfg.model), "nominal_friction": asdict(cfg.plant.nominal.friction),
        "dt": cfg.plant.dt, "nominal_sensor": cfg.region.nominal_sensor,
        # the nominal plant the cost ran through (J, B re-identified with model.identify_plant)
        "nominal_plant": {"J": nominal.J, "B": nominal.B},
    }, tmp)
    tmp.replace(path)  # atomic: a kill never leaves a half-written checkpoint


def main(cfg: TrainConfig, out: Path, raw_cfg=None) -> int:
    t_start = time.time()
    device = resolve_device(cfg.device)
    loop = cfg.plant.loop(cfg.sensors, cfg.controller)
    cfg_dict = OmegaConf.to_container(raw_cfg, resolve=True) if raw_cfg is not None else asdict(cfg)
    ck_path = out / CHECKPOINT

    ck = None
    if cfg.resume:  # checked before any work is done
        if not ck_path.exists():
            raise ConfigError(f"resume: no {CHECKPOINT} in the run directory {str(out)!r}; "
                              "pass hydra.run.dir=<the interrupted run's directory>")
        ck = load_checkpoint(ck_path, "resume")
        if (ck["model"] != asdict(cfg.model) or ck["region"] != cfg.region.name
                or ck.get("nominal_sensor", "none") != cfg.region.nominal_sensor):
            raise ConfigError("resume: the checkpoint's model, region or region.nominal_sensor differs from this config")

    print(f"recording {cfg.region.n_train} + {cfg.region.n_heldout} '{cfg.region.name}' commands on the "
          f"'{cfg.plant.simulated}' plant ...")
    train, heldout = record(loop, cfg.region), record(loop, cfg.region, heldout=True)
    if ck is not None:  # the weights come from the checkpoint: skip the (slower) initial fit
        model = LuGreMBNN(cfg.model, cfg.plant.nominal.friction, cfg.plant.dt, cfg.region.stribeck)
        init_report = ck["history"].get("init_report", {})
    else:
        model, init_report = build_model(cfg, train)
        if init_report:
            found = {**init_report["identified"], **init_report.get("identified_plant", {})}
            print("identified parameters: " + ", ".join(f"{k} = {v:.4g}" for k, v in found.items()))
    nominal = training_plant(cfg, init_report)
    if cfg.optim.name == "lm":
        opt = LevenbergMarquardt(model.parameters(), cfg.optim.lm_lambda)
    elif cfg.optim.name == "adam":
        opt = torch.optim.Adam(model.parameters(), lr=cfg.optim.lr)
    else:
        opt = torch.optim.SGD(model.parameters(), lr=cfg.optim.lr)
    history = {"cost": [], "heldout_cost": [], "lr": [], "grad_norm": []}
    epoch0 = 0
    if ck is not None:
        model.load_state_dict(ck["state_dict"])
        opt.load_state_dict(ck["optimizer"])
        history, epoch0 = ck["history"], ck["epoch"]
        print(f"resuming from epoch {epoch0}")

    train, heldout = train.to(device), heldout.to(device)
    model.to(device)

    writer = None
    if cfg.tensorboard:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(out / "tb"), purge_step=epoch0 + 1 if epoch0 else None)

    def evaluate(rec):
        with torch.no_grad():
            return float(cost(model, nominal, rec, cfg.method))

    if epoch0 == 0:
        history["initial_cost"] = evaluate(train)
        history["init_report"] = init_report
        _save(ck_path, model, opt, cfg_dict, cfg, nominal, 0, history)  # a finite checkpoint exists from the start
    # a resumed run that had already met the threshold (past min_epochs) trains no further
    done = len(history["cost"]) >= max(1, cfg.region.min_epochs) and history["cost"][-1] < cfg.region.threshold
    stop_reason = "threshold" if done else "max_epochs"
    bar = tqdm(range(epoch0, cfg.region.max_epochs), initial=epoch0, total=cfg.region.max_epochs,
               desc=f"train {cfg.region.name}", unit="epoch")
    for epoch in bar:
        if done:
            break
        if cfg.optim.name == "lm":
            _, e = opt.step(lambda: residual_jacobian(model, nominal, train), lambda: evaluate(train))
            rate = opt.lam
        else:
            opt.zero_grad()
            loss = cost(model, nominal, train, cfg.method)
            loss.backward()
            grad_norm = float(torch.nn.utils.clip_grad_norm_(model.parameters(),
                                                             cfg.optim.grad_clip or float("inf")))
            opt.step()
            e, rate = evaluate(train), cfg.optim.lr
        if not math.isfinite(e):
            bar.close()
            last = history["cost"] and len(history["cost"])
            print(f"error: training diverged at epoch {epoch + 1}: the cost is {e}; the last finite checkpoint "
                  f"(epoch {last or 0}) is kept in {ck_path}", flush=True)
            if writer:
                writer.close()
            return 3
        if cfg.optim.name == "lm":
            loss = cost(model, nominal, train, cfg.method)
            grads = torch.autograd.grad(loss, [p for p in model.parameters()])
            grad_norm = float(torch.sqrt(sum((g * g).sum() for g in grads)))
        e_ho = evaluate(heldout)
        for key, val in (("cost", e), ("heldout_cost", e_ho), ("lr", rate), ("grad_norm", grad_norm)):
            history[key].append(val)
            if writer:
                writer.add_scalar(f"train/{key}", val, epoch + 1)
        bar.set_postfix(E=f"{e:.4g}", heldout=f"{e_ho:.4g}", refresh=False)
        if (epoch + 1) % cfg.checkpoint_every == 0:
            _save(ck_path, model, opt, cfg_dict, cfg, nominal, epoch + 1, history)
        if epoch + 1 < cfg.region.min_epochs:  # neither stop rule applies yet
            continue
        if e < cfg.region.threshold:
            stop_reason = "threshold"
            break
        p = cfg.patience
        if p and len(history["cost"]) > p and e > (1 - cfg.min_rel_improvement) * history["cost"][-1 - p]:
            stop_reason = "plateau"
            break
    bar.close()
    epochs = len(history["cost"])
    converged = bool(history["cost"]) and history["cost"][-1] < cfg.region.threshold
    _save(ck_path, model, opt, cfg_dict, cfg, nominal, epochs, history)

    from .plots import plot_cost, plot_friction_estimate

    plot_cost(history, cfg.region.threshold, out / "cost.png", f"LuGre MBNN, region '{cfg.region.name}'")
    with torch.no_grad():
        _, f_hat = nominal_response(model, nominal, heldout, cfg.method)
    fig = plot_friction_estimate(heldout, f_hat, cfg.plant.dt, out / "friction_heldout.png")
    if writer:
        writer.add_figure("heldout/friction", fig, epochs)
        writer.close()
    metrics = {
        "region": cfg.region.name,
        "cost": history["cost"][-1] if history["cost"] else history.get("initial_cost"),
        "heldout_cost": history["heldout_cost"][-1] if history["heldout_cost"] else None,
        "initial_cost": history.get("initial_cost"),
        "threshold": cfg.region.threshold,
        "epochs": epochs,
        "converged": converged,
        "stop_reason": stop_reason,
        "wall_time_s": time.time() - t_start,
        "optimizer": cfg.optim.name,
        "init": cfg.model.init,
        "residual": cfg.model.residual,
        "nominal_sensor": cfg.region.nominal_sensor,
        # the cost if the learner knew the simulated plant exactly (training.floor_cost)
        "floor_cost": floor_cost(cfg.plant.simulated_stage, train.to("cpu"), cfg.plant.dt),
        "nominal_plant": {"J": nominal.J, "B": nominal.B},  # what the cost ran through (kg, N s/m)
        **({"identified_lugre": init_report["identified"],
            "cost_identified_analytic": init_report["cost_identified_params"]} if init_report else {}),
        "hidden": list(cfg.model.sizes()),
        "units": "cost, heldout_cost, initial_cost, floor_cost, threshold: (mm/s)^2, eq 25 averaged over the window",
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    print(f"region {cfg.region.name}: E = {metrics['cost']:.4g} (mm/s)^2, held-out {metrics['heldout_cost']:.4g}, "
          f"{epochs} epochs, converged={converged} ({stop_reason}), {metrics['wall_time_s']:.0f} s -> {out}")
    return 0
