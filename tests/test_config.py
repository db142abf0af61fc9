"""Config loading: defaults resolve, bad values are refused naming the file and key."""

import dataclasses
import json
import shlex
import types
import typing
from pathlib import Path

import pytest
import yaml

from clfluid.cli.main import main
from clfluid.config.interpolation import (InterpolationConfig, interpolation_config_from_dict,
                                          load_interpolation_config)
from clfluid.config.loader import ConfigError, apply_overrides, build_dataclass, read_dict, to_dict, value_at
from clfluid.config.render import RenderConfig
from clfluid.config.simulation import SimulationConfig, load_simulation_config, simulation_config_from_dict
from clfluid.experiment.plan import load_plan

REPO = Path(__file__).resolve().parents[1]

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
    ({"advection": {"velocity_trace": "centres"}}, "advection.velocity_trace", "one of"),
    ({"advection": {"scheme": "maccormack", "velocity_trace": "cells"}}, "advection.velocity_trace",
     "cells needs scheme: semi-lagrangian, got scheme: maccormack"),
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


def test_the_velocity_trace_auto_is_cells_under_semi_lagrangian_and_faces_under_maccormack():
    assert simulation_config_from_dict(SMALL).advection.resolved_velocity_trace() == "cells"
    mc = simulation_config_from_dict({**SMALL, "advection": {"scheme": "maccormack"}})
    assert mc.advection.resolved_velocity_trace() == "faces"
    faces = simulation_config_from_dict({**SMALL, "advection": {"velocity_trace": "faces"}})
    assert faces.advection.resolved_velocity_trace() == "faces"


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


# --- keys that the chosen kind or mode does not read ----------------------------------

def _sections(cls, prefix=()):
    """``(key path, config class)`` of every section of schema ``cls`` (list items: 0)."""
    yield prefix, cls
    for f in dataclasses.fields(cls):
        tp = typing.get_type_hints(cls)[f.name]
        if typing.get_origin(tp) in (typing.Union, types.UnionType):
            tp = next(a for a in typing.get_args(tp) if a is not type(None))
        path = prefix + (f.name,)
        if typing.get_origin(tp) is tuple and typing.get_args(tp):
            tp, path = typing.get_args(tp)[0], path + ("0",)
        if dataclasses.is_dataclass(tp):
            yield from _sections(tp, path)


def _kind_cases():
    """(schema, selector, kind, key, a kind that reads key) for every key that some kind
    of its selector does not read: all READS declarations of the three config schemas."""
    for schema in (SimulationConfig, InterpolationConfig, RenderConfig):
        for path, cls in _sections(schema):
            for selector, table in getattr(cls, "READS", {}).items():
                for key in {k for ks in table.values() for k in ks}:
                    reader = next(kind for kind, read in table.items() if key in read)
                    for kind in (kind for kind, read in table.items() if key not in read):
                        yield schema, ".".join(path + (selector,)), kind, ".".join(path + (key,)), reader


KIND_CASES = sorted(_kind_cases(), key=lambda c: (c[0].__name__, *c[1:]))
#: values of keys whose defaults alone do not validate, and the kinds that need them
SAMPLE = {"t.keys": [[0, 0.5]]}
NEEDS = {("t.kind", "keys"): {"t.keys": SAMPLE["t.keys"]}}
#: a value other than the default, for defaults that are null
OTHER = {"t1": 1.0, "y_range": [0.1, 0.2], "start": [1.0, 2.0], "v1": 1.5, "v2": 1.5}


def _other(key, value):
    """A valid value of ``key`` other than its default ``value``."""
    if value is None:
        return OTHER[key.rsplit(".", 1)[-1]]
    if isinstance(value, bool):
        return not value
    if isinstance(value, (int, float)):
        return value + 1 if isinstance(value, int) else (value + 0.25 if value <= 0.5 else value - 0.25)
    if isinstance(value, str):
        return {"view-plane": "volume", "rigid": "affine", "y": "x", "fraction": "arc"}[value]
    return [_other(key, v) for v in value]


def _build(schema, sets):
    """The schema's defaults (with the inputs an interpolation needs) plus ``sets``."""
    base = {InterpolationConfig: {"inputs": {"first": "a", "second": "b"}}, SimulationConfig: {"sources": [{}]}}
    base = base.get(schema, {})
    data = apply_overrides(base, [f"{k}={json.dumps(v)}" for k, v in sets.items()], schema=schema)
    return build_dataclass(schema, data, src="case.yaml")


def test_every_kind_switch_of_the_schema_is_covered():
    selectors = {(c[0].__name__, c[1]) for c in KIND_CASES}
    assert {("InterpolationConfig", "t.kind"), ("SimulationConfig", "wind.strength.kind"),
            ("SimulationConfig", "wind.mode"), ("SimulationConfig", "sources.0.shape"),
            ("InterpolationConfig", "speed.mode"), ("InterpolationConfig", "deformation.method"),
            ("InterpolationConfig", "centre_lines.auto.method"), ("RenderConfig", "camera.projection")} <= selectors


@pytest.mark.parametrize("schema, selector, kind, key, reader", KIND_CASES,
                         ids=[f"{c[0].__name__[:-6]}-{c[1]}={c[2]}-{c[3]}" for c in KIND_CASES])
def test_a_key_the_chosen_kind_does_not_read_is_refused_and_taken_by_a_kind_that_reads_it(schema, selector, kind,
                                                                                           key, reader):
    value = SAMPLE.get(key, value_at(to_dict(schema()), key))
    with pytest.raises(ConfigError) as err:
        _build(schema, {selector: kind, **NEEDS.get((selector, kind), {}), key: value})
    msg = str(err.value)
    shown = (lambda k: k.replace(".0.", "[0]."))
    assert msg.startswith(f"case.yaml: key '{shown(key)}': {shown(selector)}: {kind} does not read "), msg
    assert f"--set {selector}={reader}" in msg or f"{shown(selector).rsplit('.', 1)[-1]}: {reader}" in msg, msg
    # the negative control: with a kind that reads it, the same key is taken
    other = _other(key, value)
    cfg = _build(schema, {selector: reader, **NEEDS.get((selector, reader), {}), key: other})
    assert value_at(read_dict(cfg), key) == other != value


def test_the_interpolate_help_example_is_refused_with_the_form_that_works():
    path = "experiments/interpolations/wind_smoke.yaml"
    with pytest.raises(ConfigError) as err:
        load_interpolation_config(path, ["t.value=0.25"])
    msg = str(err.value)
    assert "key 't.value'" in msg and "t.kind: ramp does not read value" in msg
    suggested = shlex.split(msg.split("(--set ", 1)[1].rstrip(")"))
    cfg = load_interpolation_config(path, suggested)
    assert (cfg.t.kind, cfg.t.value) == ("constant", 0.25)


def test_the_same_key_in_a_yaml_file_is_refused(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("grid: {resolution: [10, 10, 5], cell_size: 0.1}\nsources: [{centre: [0.5, 0.1, 0.25]}]\n"
                    "wind: {strength: {kind: ramp, start: 0, end: 1, value: 0.3}}\n")
    with pytest.raises(ConfigError, match=r"c.yaml: key 'wind.strength.value': wind.strength.kind: ramp does not "
                                          r"read value .*write wind.strength: \{kind: constant, value: 0.3\}"):
        load_simulation_config(path)


def test_setting_the_kind_drops_the_old_kinds_keys_but_not_keys_given_with_it():
    path = "experiments/interpolations/wind_smoke.yaml"             # t: {kind: ramp, start: 0.0, end: 1.0}
    for sets in (["t.kind=constant", "t.value=0.25"], ["t.value=0.25", "t.kind=constant"]):
        cfg = load_interpolation_config(path, sets)
        assert (cfg.t.kind, cfg.t.value) == ("constant", 0.25)
    with pytest.raises(ConfigError, match="t.kind: constant does not read start"):
        load_interpolation_config(path, ["t.start=0.3", "t.kind=constant"])
    with pytest.raises(ConfigError, match="t.kind: ramp does not read value"):
        load_interpolation_config(path, ["t.value=0.25", "t.kind=ramp"])
    # a switch in another section: the file's tube keys (here of centre_lines) go with it
    cfg = load_interpolation_config(path, ["deformation.method=mls", "centre_lines.auto.method=rows",
                                           "centre_lines.control_points=12"])
    assert cfg.deformation.method == "mls" and cfg.centre_lines.control_points == 12
    with pytest.raises(ConfigError, match="deformation.method: tube does not read centre_lines.control_points"):
        load_interpolation_config(path, ["centre_lines.control_points=12"])


def test_an_unknown_key_says_which_keys_it_may_have_meant(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("grid: {resolutoin: [10, 10, 5]}\n")
    with pytest.raises(ConfigError, match=r"key 'grid.resolutoin': unknown key \(did you mean 'resolution'\?\)"):
        load_simulation_config(path)
    path.write_text("grid: {resolution: [10, 10, 5], cell_size: 0.1}\nsources: [{centre: [0.5, 0.1, 0.25]}]\n")
    with pytest.raises(ConfigError, match=r"key 'wind.strenght': unknown key \(did you mean 'strength'\?\)"):
        load_simulation_config(path, ["wind.strenght.value=1"])
    with pytest.raises(ConfigError, match=r"key 'zzz': unknown key \(allowed here"):
        load_simulation_config(path, ["zzz=1"])


# --- what a run will use: --print-config; paths -----------------------------------------

def _print_config(capsys, *args):
    capsys.readouterr()
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    assert code == 0, err
    return out


def _tree(root):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def test_print_config_prints_the_resolved_config_and_runs_and_writes_nothing(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    sim = REPO / "experiments" / "simulations" / "wind_quick.yaml"
    sets = ["time.steps=7", "wind.strength={kind: constant, value: 0.3}"]
    out = _print_config(capsys, "simulate", sim, "--out", "runs/never", "--print-config",
                        *[a for s in sets for a in ("--set", s)])
    data = yaml.safe_load(out)
    assert data["time"]["steps"] == 7 and data["wind"]["strength"] == {"kind": "constant", "value": 0.3}
    assert "direction" not in data["wind"]               # inflow does not read it: not shown
    assert simulation_config_from_dict(data) == load_simulation_config(sim, sets)
    interp = REPO / "experiments" / "interpolations" / "wind_smoke.yaml"
    sets = ["t.kind=constant", "t.value=0.25", "inputs.first=a", "inputs.second=b"]
    out = _print_config(capsys, "interpolate", interp, "--print-config", *[a for s in sets for a in ("--set", s)])
    data = yaml.safe_load(out)
    assert data["t"] == {"kind": "constant", "value": 0.25} and data["inputs"]["first"] == str((tmp_path / "a").resolve())
    assert "control_points" not in data["centre_lines"] and "variant" not in data["deformation"]
    # it loads back to the same config, from a file in another folder too
    (tmp_path / "elsewhere").mkdir()
    copy = tmp_path / "elsewhere" / "printed.yaml"
    copy.write_text(out)
    assert interpolation_config_from_dict(data) == load_interpolation_config(copy)
    assert read_dict(load_interpolation_config(copy)) == read_dict(load_interpolation_config(interp, sets))
    assert _tree(tmp_path) == ["elsewhere", "elsewhere/printed.yaml"]


def test_run_print_config_prints_each_selected_stage_as_it_would_run(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    exp = REPO / "experiments" / "wind_smoke.yaml"
    sets = ["interp.t.kind=constant", "interp.t.value=0.3", "simulate.time.steps=12"]
    out = _print_config(capsys, "run", exp, "--quick", "--stages", "calm", "interp", "--print-config",
                        *[a for s in sets for a in ("--set", s)])
    docs = list(yaml.safe_load_all(out))
    assert out.startswith("# stage calm (simulate)\n") and "# stage interp (interpolate)\n" in out
    plan = load_plan(exp, quick=True, overrides=sets)
    calm, interp = docs
    assert calm["time"]["steps"] == 12 and simulation_config_from_dict(calm) == plan.stages["calm"].config
    assert interp["t"] == {"kind": "constant", "value": 0.3}
    assert read_dict(interpolation_config_from_dict(interp)) == read_dict(plan.stages["interp"].config)
    assert _tree(tmp_path) == []

    assert main(["run", str(exp), "--stages", "fig3_strips", "--print-config"]) == 2
    assert "a figure stage has no config of its own" in capsys.readouterr().err


def test_paths_in_a_file_are_relative_to_it_and_on_the_command_line_to_the_working_folder(capsys, tmp_path,
                                                                                          monkeypatch):
    project = tmp_path / "project"
    (project / "configs").mkdir(parents=True)
    (project / "configs" / "interp.yaml").write_text("inputs: {first: ../runs/calm, second: /data/windy}\n")
    (project / "configs" / "sim.yaml").write_text("time: {steps: 5}\n")
    (project / "exp.yaml").write_text("stages:\n  calm: {kind: simulate, config: configs/sim.yaml}\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    out = _print_config(capsys, "interpolate", project / "configs" / "interp.yaml", "--print-config")
    inputs = yaml.safe_load(out)["inputs"]
    assert inputs["first"] == str((project / "runs" / "calm").resolve()) and inputs["second"] == "/data/windy"
    out = _print_config(capsys, "interpolate", "../project/configs/interp.yaml", "--print-config",
                        "--set", "inputs.first=mine/calm")
    assert yaml.safe_load(out)["inputs"]["first"] == str((elsewhere / "mine" / "calm").resolve())
    # an experiment's stage configs: relative to the experiment file; from --set, to here
    assert load_plan(project / "exp.yaml").stages["calm"].config.time.steps == 5
    (elsewhere / "mine.yaml").write_text("time: {steps: 9}\n")
    plan = load_plan("../project/exp.yaml", overrides=["calm.stage.config=mine.yaml"])
    assert plan.stages["calm"].config.time.steps == 9


@pytest.mark.parametrize("command, config", [("simulate", "simulations/wind_quick.yaml"),
                                             ("interpolate", "interpolations/wind_smoke.yaml")])
def test_the_set_example_of_help_works_on_a_shipped_config(capsys, monkeypatch, command, config):
    monkeypatch.setenv("COLUMNS", "1000")
    with pytest.raises(SystemExit):
        main([command, "--help"])
    line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.lstrip().startswith("--set"))
    example = shlex.split(line.split("e.g. ", 1)[1])
    assert len(example) == 1, line
    out = _print_config(capsys, command, REPO / "experiments" / config, "--print-config", "--set", example[0])
    key, value = example[0].split("=", 1)
    assert value_at(yaml.safe_load(out), key) == yaml.safe_load(value)
