"""The nodes' parameter schemas: docs tables, shipped parameter files, descriptors, checks."""

from __future__ import annotations

import dataclasses
import math

import pytest
import yaml
from conftest import CONFIG_DIR, REPO

from auv_bringup.parameter_docs import DEFAULT_PAGE, SCHEMAS, render
from auv_controllers.guards import GuardConfig
from auv_controllers.parameters import (
    GUARD_FIELDS,
    PARAMETERS,
    SETTINGS_FIELDS,
    check_parameters,
    settings_changes,
    start_values,
)
from auv_controllers.settings import AutopilotSettings, load_settings
from auv_dynamics.errors import ConfigError
from auv_dynamics.model import load_vehicle
from auv_dynamics.parameter_schema import (
    ParameterSpec,
    check_value,
    markdown_table,
    replace_table,
    yaml_mismatches,
)
from auv_dynamics.plant import PlantSettings
from auv_dynamics.plant_parameters import PARAMETERS as PLANT_PARAMETERS
from auv_dynamics.plant_parameters import parse_start_gate, plant_settings
from auv_ros.ros_parameters import declaration, descriptor

MODEL = load_vehicle(CONFIG_DIR / "vehicle.yaml")
DESIGN = load_settings(CONFIG_DIR / "autopilot.yaml")
FILES = {
    "auv_plant": "plant.yaml",
    "depth_autopilot": "depth_autopilot.yaml",
    "cage_target": "cage.yaml",
}


def test_docs_tables_are_the_schemas():
    text = DEFAULT_PAGE.read_text()
    assert render(text) == text, (
        "docs/interfaces.md parameter tables differ from the schemas: "
        "run python -m auv_bringup.parameter_docs"
    )
    for node, specs in SCHEMAS.items():  # every parameter has its row
        for spec in specs:
            assert f"| `{spec.name}` |" in text, (node, spec.name)


def test_a_docs_table_that_disagrees_is_caught():
    text = DEFAULT_PAGE.read_text()
    edited = text.replace(
        "| `input_timeout` | double | 0.5 |", "| `input_timeout` | double | 0.25 |"
    )
    assert edited != text and render(edited) == text
    with pytest.raises(ValueError, match="no '<!-- parameters: auv_plant"):
        replace_table("no tables here", "auv_plant", "")


@pytest.mark.parametrize("node", sorted(FILES))
def test_shipped_parameter_files_hold_the_schema_defaults(node):
    params = yaml.safe_load((CONFIG_DIR / FILES[node]).read_text())[node]["ros__parameters"]
    defaults = start_values(MODEL, DESIGN) if node == "depth_autopilot" else None
    assert yaml_mismatches(SCHEMAS[node], params, defaults) == []
    names = [spec.name for spec in SCHEMAS[node]]
    assert [k for k in names if k in params] == list(params)  # in schema order


def test_yaml_mismatches_name_the_key():
    specs = (ParameterSpec("rate_hz", 100.0, "Hz", "rate", 1.0, 1000.0),)
    assert yaml_mismatches(specs, {"rate_hz": 100}) == [
        "rate_hz: 100 in the file, the schema's default is 100.0"
    ]
    assert yaml_mismatches(specs, {"rate": 100.0}) == ["rate: not a parameter of the schema"]


def test_every_core_target_exists():
    settings = {f.name for f in dataclasses.fields(AutopilotSettings)}
    guards = {f.name for f in dataclasses.fields(GuardConfig)}
    assert set(SETTINGS_FIELDS.values()) <= settings and set(GUARD_FIELDS.values()) <= guards
    assert SETTINGS_FIELDS["lq_rho"] == "rho"  # one value, three names: lq.rho, lq_rho, rho
    assert (
        next(s for s in PARAMETERS if s.name == "lq_rho").default_from == "autopilot_file lq.rho"
    )
    assert settings_changes({"lq_rho": 50.0, "disturbances": ["none"], "input_timeout": 1.0}) == {
        "rho": 50.0,
        "disturbances": (),
    }
    plant = plant_settings(
        {spec.name: spec.default for spec in PLANT_PARAMETERS}
        | {"noise_std_theta": 0.01, "initial_depth": 3.0, "rate_hz": 50.0}
    )
    assert plant == PlantSettings(
        step_ns=20_000_000, noise_std=(0.0, 0.01, 0.0, 0.0), initial_state=(0.0, 0.0, 0.0, 3.0)
    )


def test_guard_config_of_the_defaults():
    values = {spec.name: spec.default for spec in PARAMETERS}
    config = GuardConfig.from_parameters(values | {"plane_limit": 1.0}, MODEL, sim_time=True)
    assert config.plane_limit == MODEL.plane_limit  # never above the vehicle's
    assert (config.input_timeout, config.failsafe, config.max_pitch) == (
        0.5,
        "neutral",
        math.radians(60.0),
    )
    assert config.plane_rate_limit == MODEL.plane_rate_limit and config.sim_time


@pytest.mark.parametrize("specs", list(SCHEMAS.values()), ids=list(SCHEMAS))
def test_descriptors_come_from_the_schema(specs):
    for spec in specs:
        d = descriptor(spec)
        assert d.description.startswith(spec.description) and d.read_only == spec.read_only
        ranged = spec.low is not None and spec.high is not None
        if spec.kind is float:
            assert len(d.floating_point_range) == ranged and not d.integer_range
            if ranged:
                r = d.floating_point_range[0]
                assert (r.from_value, r.to_value, r.step) == (spec.low, spec.high, 0.0)
        elif spec.kind is int:
            assert len(d.integer_range) == ranged and not d.floating_point_range
        else:
            assert not d.floating_point_range and not d.integer_range
        assert (spec.choices is None) == (d.additional_constraints == "")
        name, value, _ = declaration(spec)
        assert name == spec.name and (value == spec.default or isinstance(spec.default, tuple))


def test_check_value_types_ranges_and_choices():
    spec = ParameterSpec("input_timeout", 0.5, "s", "timeout", 0.02, 60.0)
    assert check_value(spec, 2, "f.yaml") == 2.0 and isinstance(
        check_value(spec, 2, "f.yaml"), float
    )
    for value, problem in (
        (True, "must be a number, got True"),
        ("1", "must be a number, got '1'"),
        (math.inf, "must be finite, got inf"),
        (61.0, "must be in [0.02, 60] s, got 61.0"),
    ):
        with pytest.raises(ConfigError) as info:
            check_value(spec, value, "f.yaml")
        assert (info.value.source, info.value.key, info.value.problem) == (
            "f.yaml",
            "input_timeout",
            problem,
        )
    with pytest.raises(ConfigError, match="must be one of \\['a', 'b'\\], got 'c'"):
        check_value(ParameterSpec("x", "a", "-", "x", choices=("a", "b")), "c", "f")
    with pytest.raises(TypeError, match="range needs an int or double"):
        ParameterSpec("x", "a", "-", "x", 0.0, 1.0)


def test_launch_check_keeps_its_messages_and_adds_the_ranges():
    with pytest.raises(ConfigError, match="above the vehicle file's physical limit"):
        check_parameters({"plane_limit": 0.6}, MODEL, "depth_autopilot")
    with pytest.raises(ConfigError, match="failsafe must be one of"):
        check_parameters({"failsafe": "explode"}, MODEL, "depth_autopilot")
    with pytest.raises(ConfigError, match="must be > 0 s, got 0"):
        check_parameters({"input_timeout": 0.0}, MODEL, "depth_autopilot")
    with pytest.raises(
        ConfigError
    ) as info:  # passes the old rules, outside the descriptor's range
        check_parameters({"input_timeout": 90.0}, MODEL, "depth_autopilot")
    assert (info.value.key, info.value.problem) == (
        "input_timeout",
        "must be in [0.02, 60] s, got 90.0",
    )
    check_parameters(
        {spec.name: spec.default for spec in PARAMETERS} | start_values(MODEL, DESIGN), MODEL, "ok"
    )


def test_docs_table_rows():
    row = markdown_table(
        [
            ParameterSpec(
                "lq_rho",
                400.0,
                "-",
                "LQ weight | rho",
                1e-3,
                1e6,
                maps_to="AutopilotSettings.rho",
                default_from="autopilot_file lq.rho",
            )
        ]
    )
    assert row.splitlines()[2] == (
        "| `lq_rho` | double | 400.0 (from autopilot_file lq.rho) | - | [0.001, 1e+06] | "
        "LQ weight \\| rho | `AutopilotSettings.rho` |"
    )
    assert (REPO / "docs" / "interfaces.md") == DEFAULT_PAGE


def test_start_gate_entries_parse_and_a_bad_one_is_named():
    assert parse_start_gate(("/cage/odometry=3", "/clock=0")) == {"/cage/odometry": 3, "/clock": 0}
    assert parse_start_gate(()) == {}
    for bad in ("/cage/odometry", "cage=2", "/cage/odometry=two", "/x=-1"):
        with pytest.raises(ValueError, match=f"start_gate: '{bad}' is not"):
            parse_start_gate((bad,))
