"""Loading the shipped scenario, and one clear line for every kind of bad value."""
import shutil
from pathlib import Path

import pytest
import yaml

from dct_sim.config import config_dir, load_config
from dct_sim.schema import ConfigError


def test_shipped_scenario_loads():
    cfg = load_config()
    assert cfg.scenario.throttle == 0.5
    assert cfg.hydraulics.bulk_modulus_pa == pytest.approx(1.4e9)   # read as a number, not '1.4e9'


@pytest.fixture
def tree(tmp_path):
    for f in config_dir().glob("*.yaml"):
        shutil.copy(f, tmp_path / f.name)
    return tmp_path


def edit(path: Path, change):
    data = yaml.safe_load(path.read_text())
    change(data)
    path.write_text(yaml.safe_dump(data))


@pytest.mark.parametrize("file,change,key,expected", [
    ("scenario_paper.yaml", lambda d: d["scenario"].pop("throttle"), "scenario.throttle", "<missing>"),
    ("scenario_paper.yaml", lambda d: d["scenario"].update(thrott=0.5), "scenario.thrott", "no such key"),
    ("scenario_paper.yaml", lambda d: d["scenario"].update(throttle="half"), "scenario.throttle", "a number"),
    ("scenario_paper.yaml", lambda d: d["scenario"].update(throttle=1.5), "scenario.throttle", "in [0.0, 1.0]"),
    ("scenario_paper.yaml", lambda d: d["scenario"].update(end_time_s=float("nan")), "scenario.end_time_s", "finite"),
    ("scenario_paper.yaml", lambda d: d["scenario"].update(exchange_step_s=-1e-4), "scenario.exchange_step_s", "positive"),
    ("scenario_paper.yaml", lambda d: d["scenario"].update(exchange_step_s=2e-2), "scenario.exchange_step_s", "in [-inf, 0.01]"),
    ("scenario_paper.yaml", lambda d: d["scenario"].update(macro_step_s=1e-4), "scenario.macro_step_s",
     "beside scenario.exchange_step_s"),
    ("scenario_paper.yaml", lambda d: d["scenario"].update(plant_input_sub_step_s=0.0), "scenario.plant_input_sub_step_s",
     "positive"),
    ("scenario_paper.yaml", lambda d: d["scenario"].update(plant_input_sub_step_s=1e-6), "scenario.plant_max_sub_step_s",
     "at most plant_input_sub_step_s"),
    ("scenario_paper.yaml", lambda d: d["scenario"].update(exchange_step_s=5e-6, plant_input_sub_step_s=1e-5),
     "scenario.plant_max_sub_step_s", "at most exchange_step_s"),
    ("scenario_paper.yaml", lambda d: d["scenario"].update(end_time_s=0.0, shift_command_time_s=0.1),
     "scenario.end_time_s", "positive"),
    ("scenario_paper.yaml", lambda d: d["scenario"].update(shift_command_time_s=0.5), "scenario.end_time_s",
     "after shift_command_time_s"),
    ("scenario_paper.yaml", lambda d: d["scenario"].update(engine_model="diesel"), "scenario.engine_model", "one of"),
    ("scenario_paper.yaml", lambda d: d["include"].pop("hydraulics"), "include.hydraulics", "<missing>"),
    ("scenario_paper.yaml", lambda d: d["scenario"].update(initial_engine_speed_rad_s=200.0),
     "scenario.initial_engine_speed_rad_s", "3rd-gear overall ratio"),
    ("hydraulics.yaml", lambda d: d.update(bulk_modulus_pa=0), "bulk_modulus_pa", "positive"),
    ("hydraulics.yaml", lambda d: d.update(exhaust_pressure_pa=2e6), "exhaust_pressure_pa", "below supply"),
    ("synchroniser.yaml", lambda d: d["cone"].update(friction_dynamic=True), "cone.friction_dynamic", "a number"),
    ("synchroniser.yaml", lambda d: d["chamfer"].update(hub_teeth=36.5), "chamfer.hub_teeth", "integer"),
])
def test_bad_values_give_one_line(tree, file, change, key, expected):
    edit(tree / file, change)
    with pytest.raises(ConfigError) as info:
        load_config(tree / "scenario_paper.yaml")
    msg = str(info.value)
    assert "\n" not in msg
    assert file in msg and key in msg and expected in msg


def test_missing_file_and_bad_yaml(tree):
    with pytest.raises(ConfigError, match="an existing YAML file"):
        load_config(tree / "nope.yaml")
    (tree / "vehicle.yaml").write_text("mass_kg: [1, 2\n")
    with pytest.raises(ConfigError, match="valid YAML"):
        load_config(tree / "scenario_paper.yaml")
