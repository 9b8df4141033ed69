"""The presets are files: the values of the group options live in configs/<group>/<name>.yaml.

Hydra composes them for the scripts (``region=reverse``), ``lugre_torch.presets`` reads the same files
without Hydra (``RegionConfig.preset("reverse")``), and the dataclasses keep the types and the
validation. Here: each preset file holds the numbers the code held before (written out below as the
independent reference), the scripts' composed configs are their schemas plus what their own files say,
train.py's region=start is reproduce.py's start run but for what configs/reproduce.yaml changes, a new
plant is one file on Hydra's search path, one hydra/default.yaml serves every script, and each named
variant in ``configs/experiment/`` composes and trains for one epoch.
"""
from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest

import scriptrun
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from lugre_torch import presets
from lugre_torch.errors import ConfigError
from lugre_torch.cli import store
from lugre_torch.learning.optim import OptimConfig
from lugre_torch.learning.records import RegionConfig
from lugre_torch.physics.loop import Controller, PlantConfig
from lugre_torch.physics.params import DRIFT, Effects, LuGre, Stage, StribeckSwitch, drifted_table1
from lugre_torch.physics.sensors import Sensors

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
EXPERIMENTS = sorted(p.stem for p in (CONFIGS / "experiment").glob("*.yaml"))
PRESETS = {"plant": PlantConfig, "region": RegionConfig, "optim": OptimConfig}


def composed(script: str, overrides: list[str] = ()):
    """The script's config as Hydra composes it, as its schema's object (not validated)."""
    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        cfg = compose(config_name=script, overrides=list(overrides))
    merged = OmegaConf.merge(OmegaConf.structured(store.SCHEMAS[script]), cfg)
    return OmegaConf.to_object(merged)


def own_values(script: str) -> dict:
    """What a primary config sets beyond its group options (not its defaults list, not Hydra's settings)."""
    node = OmegaConf.to_container(OmegaConf.load(CONFIGS / f"{script}.yaml"))
    return {k: v for k, v in node.items() if k not in ("defaults", "hydra")}


# ----------------------------------------------------------------------------------------------
# (a) the files hold the numbers the code held (the tables REGION_DEFAULTS, OPTIM_DEFAULTS and
# params.realistic before the presets became files), written out here independently
# ----------------------------------------------------------------------------------------------
TABLE1 = Stage(J=5.37, B=111.65, friction=LuGre(Fs=21.49, Fc=13.02, vs=5.01e-3, sigma0=2.61e6, sigma1=1.28e4,
                                                sigma2=0.0, stribeck_exponent=1.0))
DRIFTED = Stage(J=5.4237, B=114.9995, friction=LuGre(Fs=27.937, Fc=16.275, vs=0.004008, sigma0=1.566e6,
                                                     sigma1=1.664e4, sigma2=0.0, stribeck_exponent=1.0))
REGION_BEFORE = {
    "start": dict(duration=1.0, amplitude_mm_s=(25.0, 40.0), rate=(2.0, 9.0), frequency_hz=None, window="all",
                  threshold=0.01, nominal_sensor="none", max_epochs=200),
    "reverse": dict(duration=1.5, amplitude_mm_s=(30.0, 40.0), rate=None, frequency_hz=(0.5, 5.0),
                    window="after_measured_peak", threshold=0.02, nominal_sensor="alpha_beta", max_epochs=200),
    "all": dict(duration=1.0, amplitude_mm_s=None, rate=None, frequency_hz=None, window="all", threshold=0.01,
                nominal_sensor="none", max_epochs=200),  # 40 until the validation rule was left to stop it
}
OPTIM_BEFORE = {"lm": dict(lm_lambda=1e-2, lr=None, grad_clip=None),
                "adam": dict(lr=1e-4, grad_clip=0.0, lm_lambda=None),
                "sgd": dict(lr=1e-6, grad_clip=1e3, lm_lambda=None)}  # the paper's eq 38 and its clip
REALISTIC_EFFECTS = Effects(ripple_amplitude=[1.5, 0.6], ripple_phase=[0.0, 1.0], pitch=0.024, coulomb_variation=0.08,
                            coulomb_wavelength=0.06, negative_coulomb=0.88, negative_static=0.94, drift_rate=-0.02)


@pytest.mark.parametrize("name", sorted(REGION_BEFORE))
def test_each_region_file_holds_the_values_the_code_held(name):
    preset = RegionConfig.preset(name).validate()
    assert preset == RegionConfig(name=name, n_train=16, n_heldout=4, min_epochs=0, seed=0, **REGION_BEFORE[name])
    assert composed("train", [f"region={name}"] + (["data=emps"] if name == "all" else [])).region == preset


@pytest.mark.parametrize("name", sorted(OPTIM_BEFORE))
def test_each_optim_file_holds_the_values_the_code_held(name):
    preset = OptimConfig.preset(name).validate()
    assert preset == OptimConfig(name=name, **OPTIM_BEFORE[name])
    assert composed("train", [f"optim={name}"]).optim == preset


def test_the_plant_files_hold_the_values_the_code_held():
    table1 = PlantConfig.preset("table1")
    assert table1 == PlantConfig()  # the schema's defaults are Table 1 too (PlantConfig() in Python)
    assert (table1.name, table1.nominal, table1.true, table1.stribeck) == ("table1", TABLE1, DRIFTED, StribeckSwitch())
    assert (table1.dt, table1.simulated) == (5e-4, "true")
    assert table1.true == drifted_table1()
    for key, factor in DRIFT.items():  # the drifted decimals are Table 1 times the documented drift
        obj, base = (table1.true, TABLE1) if key in ("J", "B") else (table1.true.friction, TABLE1.friction)
        assert getattr(obj, key) == pytest.approx(factor * getattr(base, key), rel=1e-12), key
    realistic = PlantConfig.preset("realistic")
    true = dataclasses.replace(DRIFTED, friction=dataclasses.replace(DRIFTED.friction, stribeck_exponent=2.0),
                               effects=REALISTIC_EFFECTS)
    assert realistic == dataclasses.replace(table1, name="realistic", true=true)  # the rest is table1's
    assert composed("train").plant == table1
    assert composed("train", ["plant=realistic"]).plant == realistic


@pytest.mark.parametrize("group", sorted(PRESETS))
def test_every_preset_file_loads_onto_its_schema_and_validates(group):
    names = presets.options(group)
    assert names, group
    for name in names:
        obj = PRESETS[group].preset(name)
        if group == "plant":
            assert obj.name == name  # a plant's name is its file's (recorded in results)
            obj.loop(Sensors(), Controller())
        else:
            obj.validate()


def test_no_dead_keys_in_the_optimizers():
    for name, used in (("lm", {"lm_lambda"}), ("adam", {"lr", "grad_clip"}), ("sgd", {"lr", "grad_clip"})):
        cfg = OptimConfig.preset(name).validate()
        unused = {f.name for f in dataclasses.fields(cfg)} - used - {"name"}
        assert all(getattr(cfg, key) is None for key in unused), name


def test_a_field_a_preset_gives_is_named_when_missing():
    with pytest.raises(ConfigError, match=r"^region\.duration: must be given .*configs/region/reverse\.yaml"):
        RegionConfig(name="reverse").validate()
    with pytest.raises(ConfigError, match=r"^optim\.lr: must be given for optim 'adam'"):
        OptimConfig(name="adam").validate()
    with pytest.raises(ConfigError, match=r"^start_region\.threshold: must be given"):
        dataclasses.replace(RegionConfig.preset("start"), threshold=None).validate("start_region")


def test_a_bad_preset_is_one_error_naming_the_key(tmp_path):
    (tmp_path / "region").mkdir()
    start = (CONFIGS / "region" / "start.yaml").read_text()
    (tmp_path / "region" / "typo.yaml").write_text(start.replace("duration:", "duraton:"))
    with pytest.raises(ConfigError, match=r"^region\.duraton: Key 'duraton' not in 'RegionConfig' \(in .*typo\.yaml\)"):
        presets.load(RegionConfig, "region", "typo", config_dir=tmp_path)
    with pytest.raises(ConfigError, match=r"^region: must be one of all, reverse, start \(got 'foo'\)"):
        RegionConfig.preset("foo")
    with pytest.raises(ConfigError, match=r"^region\.max_epochs: Value 'many'"):
        RegionConfig.preset("start", max_epochs="many")
    with pytest.raises(ConfigError, match=r"^plant\.true\.J: "):
        PlantConfig.preset("realistic", true={"J": "heavy"})


def test_a_bad_group_file_is_one_line_naming_the_key_and_the_file(tmp_path, capsys):
    from lugre_torch.cli.config import check_overrides

    (tmp_path / "region").mkdir()
    start = (CONFIGS / "region" / "start.yaml").read_text()
    (tmp_path / "region" / "typo.yaml").write_text(start.replace("duration:", "duraton:"))
    (tmp_path / "region" / "badval.yaml").write_text(start.replace("threshold: 0.01", "threshold: abc"))
    for option, line in (("typo", "error: region.duraton: not a setting of train.py (in region/typo.yaml; did you "
                                  "mean region.duration, region.rate, region.n_train?)"),
                         ("badval", "error: region.threshold: Value 'abc' of type 'str' could not be converted to "
                                    "Float (in region/badval.yaml)")):
        with pytest.raises(SystemExit) as exc:
            check_overrides(CONFIGS, "train", [f"region={option}", f"hydra.searchpath=[file://{tmp_path}]"])
        assert exc.value.code == 2
        assert capsys.readouterr().err.strip() == line


def test_presets_with_changes_are_the_preset_with_those_fields():
    reverse = RegionConfig.preset("reverse", n_train=2, frequency_hz=(1.0, 2.0))
    assert reverse == dataclasses.replace(RegionConfig.preset("reverse"), n_train=2, frequency_hz=(1.0, 2.0))
    assert PlantConfig.preset("realistic", dt=1e-3).dt == 1e-3


# ----------------------------------------------------------------------------------------------
# the scripts' configs: their schema, their group files and what their own file says
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("script", sorted(store.SCHEMAS))
def test_every_script_config_is_its_schema_with_its_own_files_values(script):
    schema = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(store.SCHEMAS[script]), own_values(script)))
    cfg = composed(script)
    if script == "evaluate":  # its data= is a log's file description (configs/data/emps.yaml), not a default
        assert cfg.data.name == "emps" and cfg.data.kind == "file"
        cfg = dataclasses.replace(cfg, data=schema.data)
    assert cfg == schema
    if script != "reproduce":
        assert own_values(script) == {}, "a primary config sets values beyond its group options"


@pytest.mark.parametrize("group, option, expected", [
    ("sensors", "ideal", Sensors(quantization=False, estimator="true")),
])
def test_group_options_of_the_config_store_are_the_schemas_presets(group, option, expected):
    assert getattr(composed("train", [f"{group}={option}"]), group) == expected


def test_the_default_true_plant_is_the_same_number_in_python_and_in_the_scripts():
    assert composed("train").plant.true == drifted_table1()


# ----------------------------------------------------------------------------------------------
# (b) train.py's region=start is reproduce.py's start run, but for what configs/reproduce.yaml says
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("overrides", [[], ["plant=realistic", "optim=adam", "model.hidden=7"]])
@pytest.mark.parametrize("region", ["start", "reverse"])
def test_train_and_the_run_inside_reproduce_agree_but_for_reproduce_yaml(region, overrides):
    from lugre_torch.experiments.reproduce import ReproduceConfig

    train = composed("train", [f"region={region}"] + overrides)
    rc = composed("reproduce", overrides)
    said = own_values("reproduce")[f"{region}_region"]  # what configs/reproduce.yaml changes of the region
    assert said and set(said) <= {f.name for f in dataclasses.fields(RegionConfig)}
    inner = getattr(rc, f"{region}_region")
    assert dataclasses.replace(train.region, **said) == inner
    assert {k: getattr(train.region, k) for k in said} != said  # it does change them
    # the whole training config reproduce.py runs is train.py's with that region (plant, optim, seed, patience, ...)
    assert rc.train_config(inner) == dataclasses.replace(train, region=inner)
    assert isinstance(rc, ReproduceConfig)


def test_reproduce_inputs_variant_is_keyed_by_plant_name():
    assert composed("reproduce", ["plant=realistic"]).inputs_variant() == ["direction", "ripple", "position"]
    assert composed("reproduce").inputs_variant() == []
    other = composed("reproduce", ["plant=realistic", "plant.name=mine"])  # a plant reproduce.yaml does not name
    assert other.inputs_variant() == []
    assert composed("reproduce", ["plant=realistic", "mbnn_inputs=[direction]"]).inputs_variant() == ["direction"]
    # the variant's start conditions, keyed the same way
    conds = composed("reproduce", ["plant=realistic"]).start_condition_candidates()
    assert len(conds) == 2 and all(set(c) == {"start_positions", "dwell_s"} for c in conds)
    assert composed("reproduce").start_condition_candidates() == [] and other.start_condition_candidates() == []


# ----------------------------------------------------------------------------------------------
# (c) a new plant is one YAML file
# ----------------------------------------------------------------------------------------------
def my_plant(tmp_path: Path, J: float = 6.25) -> Path:
    """tmp_path/plant/myplant.yaml: a copy of table1.yaml with its own name and the true stage's J changed."""
    (tmp_path / "plant").mkdir(parents=True, exist_ok=True)
    text = (CONFIGS / "plant" / "table1.yaml").read_text()
    assert "name: table1" in text and "  J: 5.4237" in text
    text = text.replace("name: table1", "name: myplant").replace("  J: 5.4237", f"  J: {J}")
    (tmp_path / "plant" / "myplant.yaml").write_text(text)
    return tmp_path


def test_a_new_plant_file_is_a_preset_in_python(tmp_path):
    mine = presets.load(PlantConfig, "plant", "myplant", config_dir=my_plant(tmp_path))
    mine.loop(Sensors(), Controller())  # its name needs no table of plants
    with pytest.raises(ConfigError, match=r"^plant\.name: must be a non-empty name"):
        dataclasses.replace(mine, name=" ").loop(Sensors(), Controller())
    assert mine == dataclasses.replace(PlantConfig(), name="myplant", true=dataclasses.replace(DRIFTED, J=6.25))


def test_a_new_plant_file_runs_simulate_through_hydras_search_path(tmp_path):
    configs = my_plant(tmp_path / "configs")
    out = tmp_path / "sim"
    proc = scriptrun.run([sys.executable, str(ROOT / "scripts" / "simulate.py"), "plant=myplant",
                          f"hydra.searchpath=[file://{configs}]", "command.duration=0.2", "phase.count=2", "plot=false",
                          f"hydra.run.dir={out}"], cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["plant"] == "myplant" and summary["plant_simulated"] == "true"
    d = np.load(out / "trajectory.npz")
    assert float(d["J"]) == 6.25 and float(d["B"]) == DRIFTED.B
    # an option that is in neither directory: one line naming the options, the new file's among them
    bad = scriptrun.run([sys.executable, str(ROOT / "scripts" / "simulate.py"), "plant=nosuch",
                         f"hydra.searchpath=[file://{configs}]", f"hydra.run.dir={tmp_path / 'bad'}"], cwd=ROOT,
                        timeout=300)
    assert bad.returncode == 2 and bad.stderr.strip() == \
        "error: plant: must be one of myplant, realistic, table1 (got 'nosuch')", bad.stderr
    assert not (tmp_path / "bad").exists()


def test_group_choices_come_from_the_files(capsys):
    from lugre_torch.cli.config import check_group_choices

    with pytest.raises(SystemExit) as exc:
        check_group_choices(CONFIGS, ["region=foo"])
    assert exc.value.code == 2
    assert capsys.readouterr().err.strip() == "error: region: must be one of all, reverse, start (got 'foo')"
    with pytest.raises(SystemExit):
        check_group_choices(CONFIGS, ["region@start_region=foo"])
    assert capsys.readouterr().err.strip() == \
        "error: region@start_region: must be one of all, reverse, start (got 'foo')"
    check_group_choices(CONFIGS, ["optim=adam,sgd", "plant=realistic", "region=all"])  # no exit
    assert set(store.GROUPS).isdisjoint({"plant", "region", "optim"})  # no second copy in the ConfigStore


# ----------------------------------------------------------------------------------------------
# hydra/default.yaml: written once, used by every script
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("script", sorted(store.SCHEMAS))
def test_every_script_takes_hydras_settings_from_one_file(script):
    node = OmegaConf.load(CONFIGS / f"{script}.yaml")
    assert "hydra/default" in node.defaults
    own = OmegaConf.to_container(node).get("hydra", {})
    assert own == ({"run": {"dir": own["run"]["dir"]}} if own else {})  # train and evaluate: their run dir alone
    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3", job_name=script):
        hc = compose(config_name=script, return_hydra_config=True).hydra
        run_dir, sweep_dir = str(hc.run.dir), str(hc.sweep.dir)
    middle = {"train": "start/", "evaluate": "emps/"}.get(script, "")
    assert run_dir.startswith(f"outputs/{script}/{middle}") and run_dir.count("/") == 2 + bool(middle), run_dir
    assert sweep_dir.startswith(f"multirun/{script}/")
    assert OmegaConf.to_container(hc.sweep, resolve=False)["subdir"] == "${hydra.job.num}"
    assert set(hc.callbacks) == {"failed_jobs", "keep_run_dir"} and hc.job.chdir is False


# ----------------------------------------------------------------------------------------------
# named variants
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_named_variants_compose_and_change_only_the_model(experiment):
    base, variant = composed("train"), composed("train", [f"experiment={experiment}"])
    assert variant.model != base.model
    assert dataclasses.replace(variant, model=base.model) == base


@pytest.mark.slow
@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_named_variants_train_for_one_epoch(experiment, tmp_path):
    out = tmp_path / experiment
    proc = scriptrun.run(
        [sys.executable, str(ROOT / "scripts" / "train.py"), f"experiment={experiment}", "region.n_train=2",
         "region.n_heldout=1", "region.duration=0.3", "region.max_epochs=1", "model.hidden=3", "tensorboard=false",
         f"hydra.run.dir={out}"], cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]

    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["epochs"] == 1 and metrics["cost"] > 0
    assert (out / "checkpoint.pt").is_file()
