"""Config loading: defaults resolve, bad values are refused naming the file and key."""

import pytest

from clfluid.config.loader import ConfigError, apply_overrides
from clfluid.config.simulation import load_simulation_config, simulation_config_from_dict

SMALL = {"grid": {"resolution": [10, 10, 5], "cell_size": 0.1}, "sources": [{"centre": [0.5, 0.1, 0.25]}]}


def test_ramp_schedule_is_linear_and_held_outside():
    cfg = simulation_config_from_dict({**SMALL, "wind": {"strength": {"kind": "ramp", "start": 1.0, "end": 3.0, "t0": 1.0, "t1": 2.0}}})
    s = cfg.wind.strength
    assert [s.at(t, 10) for t in (0.0, 1.0, 1.5, 2.0, 5.0)] == [1.0, 1.0, 2.0, 3.0, 3.0]


def test_null_t1_ramps_to_the_end_of_the_run():
    cfg = simulation_config_from_dict({**SMALL, "time": {"dt": 0.1, "steps": 10},
                                       "wind": {"strength": {"kind": "ramp", "start": 0.0, "end": 2.0}}})
    assert cfg.wind.strength.at(0.5, cfg.end_time) == pytest.approx(1.0)


@pytest.mark.parametrize("bad, key, expected", [
    ({"grid": {"resolution": [10, -1, 5]}}, "grid.resolution[1]", ">= 2"),
    ({"grid": {"resolutoin": [10, 10, 5]}}, "grid.resolutoin", "unknown key"),
    ({"time": {"dt": "fast"}}, "time.dt", "expected a number"),
    ({"time": {"steps": 2.5}}, "time.steps", "expected an integer"),
    ({"probe": {"cell": [10, 0, 0]}}, "probe.cell[0]", "0 <= index < 10"),
    ({"sources": [{"shape": "cone"}]}, "sources[0].shape", "one of"),
    ({"pressure": {"preconditioner": "ilu"}}, "pressure.preconditioner", "one of"),
    ({"wind": {"mode": "inflow"}, "boundaries": {"xlo": "open"}}, "wind.mode", "xlo: wall"),
])
def test_bad_values_name_the_key(bad, key, expected):
    data = {**SMALL, **bad}
    if "grid" in bad:
        data["grid"] = {**SMALL["grid"], **bad["grid"]}
    with pytest.raises(ConfigError) as err:
        simulation_config_from_dict(data, "case.yaml")
    msg = str(err.value)
    assert msg.startswith("case.yaml: ") and f"'{key}'" in msg and expected in msg


def test_overrides_are_parsed_as_yaml_and_validated(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("grid: {resolution: [10, 10, 5], cell_size: 0.1}\nsources: [{centre: [0.5, 0.1, 0.25]}]\n")
    cfg = load_simulation_config(path, ["time.steps=7", "wind.strength.value=2.5"])
    assert cfg.time.steps == 7 and cfg.wind.strength.value == 2.5
    with pytest.raises(ConfigError, match="time.steps"):
        load_simulation_config(path, ["time.steps=-3"])
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        apply_overrides({}, ["time.steps"])


def test_missing_file_and_non_mapping(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_simulation_config(tmp_path / "absent.yaml")
    p = tmp_path / "list.yaml"
    p.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="mapping at the top level"):
        load_simulation_config(p)


def test_exponent_without_a_dot_is_a_number_not_a_string(tmp_path):
    # PyYAML reads "1e-3" as a string (YAML 1.1); the loader takes it as the number it is
    path = tmp_path / "c.yaml"
    path.write_text("grid: {resolution: [10, 10, 5], cell_size: 0.1}\nsources: [{centre: [0.5, 0.1, 0.25]}]\n"
                    "pressure: {tolerance: 1e-3}\n")
    assert load_simulation_config(path).pressure.tolerance == 1e-3
    assert load_simulation_config(path, ["pressure.tolerance=2E-4"]).pressure.tolerance == 2e-4
    with pytest.raises(ConfigError, match="expected a number, got str 'e-3'"):
        load_simulation_config(path, ["pressure.tolerance=e-3"])


def test_probe_position_in_metres_picks_the_same_point_at_any_resolution():
    coarse = simulation_config_from_dict({**SMALL, "probe": {"position": [0.57, 0.33, 0.27]}})
    fine = simulation_config_from_dict({**SMALL, "grid": {"resolution": [20, 20, 10], "cell_size": 0.05},
                                        "probe": {"position": [0.57, 0.33, 0.27]}})
    assert coarse.probe_cell() == (5, 3, 2)
    assert fine.probe_cell() == (11, 6, 5)
    with pytest.raises(ConfigError, match="probe.position.*not both"):
        simulation_config_from_dict({**SMALL, "probe": {"position": [0.5, 0.5, 0.2], "cell": [1, 1, 1]}})
    with pytest.raises(ConfigError, match="probe.position.*inside the domain"):
        simulation_config_from_dict({**SMALL, "probe": {"position": [0.5, 1.5, 0.2]}})


def test_overrides_reach_into_lists_by_index():
    data = {"sources": [{"radius": 0.1}, {"radius": 0.2}]}
    out = apply_overrides(data, ["sources.1.radius=0.3", "sources.0.moving_velocity=[0.2, 0, 0]"])
    assert out == {"sources": [{"radius": 0.1, "moving_velocity": [0.2, 0, 0]}, {"radius": 0.3}]}
    assert data["sources"][1]["radius"] == 0.2            # the input is not modified
    with pytest.raises(ConfigError, match="index 2 is outside the list of 2"):
        apply_overrides(data, ["sources.2.radius=1"])
    with pytest.raises(ConfigError, match="expected an element index"):
        apply_overrides(data, ["sources.first.radius=1"])
