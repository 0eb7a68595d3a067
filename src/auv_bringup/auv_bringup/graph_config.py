"""Reading and checking config/graph.yaml and the parameter files before any node starts."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from auv_bringup.schemas import ROS_DECLARED, SCHEMAS
from auv_cage_target.motions import make_motion
from auv_controllers.estimator import check_observable
from auv_controllers.parameters import check_parameters
from auv_controllers.settings import load_settings
from auv_dynamics.config_values import load_yaml_mapping
from auv_dynamics.errors import ConfigError
from auv_dynamics.model import load_vehicle
from auv_dynamics.parameter_schema import check_values


@dataclass
class NodeSpec:
    """One node of the graph."""

    name: str
    package: str
    executable: str
    param_files: list[Path]
    overrides: dict[str, Any] = field(default_factory=dict)
    host: str = ""
    """The computer it runs on in a two-host deployment (``vehicle``, ``ship``; docs/deployment.md)."""

    def parameters(self) -> dict[str, Any]:
        """The node's parameters: its files merged in order, then the overrides."""
        merged: dict[str, Any] = {}
        for path in self.param_files:
            merged.update(node_parameters(path, self.name))
        merged.update(self.overrides)
        return merged


def node_parameters(path: Path, node_name: str) -> dict[str, Any]:
    """The ``ros__parameters`` of ``node_name`` (or ``/**``) in a ROS parameter file."""
    data = load_yaml_mapping(path)
    found: dict[str, Any] = {}
    for key in ("/**", node_name, "/" + node_name):
        if key in data:
            section = data[key]
            if not isinstance(section, Mapping) or "ros__parameters" not in section:
                raise ConfigError(str(path), key, "must contain a 'ros__parameters' mapping")
            params = section["ros__parameters"]
            if not isinstance(params, Mapping):
                raise ConfigError(str(path), f"{key}.ros__parameters", "must be a mapping")
            found.update(params)
    if not found and not any(k in data for k in ("/**", node_name, "/" + node_name)):
        raise ConfigError(
            str(path), node_name, f"no section for node '{node_name}' (keys: {sorted(data)})"
        )
    return found


def load_graph(config_dir: Path) -> list[NodeSpec]:
    """The nodes of ``config_dir/graph.yaml``, each with its parameter files checked to exist."""
    path = config_dir / "graph.yaml"
    data = load_yaml_mapping(path)
    nodes = data.get("nodes")
    if not isinstance(nodes, list) or not nodes:
        raise ConfigError(str(path), "nodes", "must be a non-empty list")
    specs = []
    for i, entry in enumerate(nodes):
        if not isinstance(entry, Mapping):
            raise ConfigError(str(path), f"nodes[{i}]", "must be a mapping")
        for key in ("name", "package", "executable"):
            if not isinstance(entry.get(key), str) or not entry[key]:
                raise ConfigError(str(path), f"nodes[{i}].{key}", "missing or not a string")
        files = entry.get("params", [])
        if not isinstance(files, list):
            raise ConfigError(str(path), f"nodes[{i}].params", "must be a list of file names")
        param_files = []
        for name in files:
            file_path = config_dir / str(name)
            if not file_path.is_file():
                raise ConfigError(
                    str(path), f"nodes[{i}].params", f"file {file_path} does not exist"
                )
            param_files.append(file_path)
        host = entry.get("host", "")
        if not isinstance(host, str):
            raise ConfigError(str(path), f"nodes[{i}].host", "must be a string (a host name)")
        specs.append(
            NodeSpec(entry["name"], entry["package"], entry["executable"], param_files, host=host)
        )
    return specs


def parse_override(text: str) -> tuple[str, str, Any]:
    """``NODE.PARAM:=VALUE`` → (node, param, YAML-parsed value)."""
    target, sep, raw = text.partition(":=")
    node, dot, param = target.partition(".")
    if not sep or not dot or not node or not param:
        raise ValueError(f"-p {text!r}: expected NODE.PARAM:=VALUE")
    try:
        value = yaml.safe_load(raw) if raw else ""
    except yaml.YAMLError:
        value = raw
    return node, param, value


def value_source(spec: NodeSpec, key: str) -> str:
    """Where ``spec``'s value of ``key`` comes from: ``-p`` (an override), the last parameter
    file that sets it, or (not set anywhere) the node's parameter files."""
    if key in spec.overrides:
        return f"-p {spec.name}.{key}:={spec.overrides[key]!r} ({spec.name})"
    for path in reversed(spec.param_files):
        if key in node_parameters(path, spec.name):
            return f"{path} ({spec.name})"
    return f"{', '.join(str(p) for p in spec.param_files) or '(no parameter file)'} ({spec.name})"


def check_node_config(spec: NodeSpec, config_dir: Path) -> None:
    """Semantic checks of what a node will load: vehicle and design files, cage motion.

    Raises ConfigError naming the file (or the ``-p`` override), the key and the problem.
    """
    try:
        _check_node_config(spec, config_dir)
    except ConfigError as exc:
        if exc.source == spec.name:  # a parameter value: name where it was set
            raise ConfigError(value_source(spec, exc.key), exc.key, exc.problem) from None
        raise


def _check_node_config(spec: NodeSpec, config_dir: Path) -> None:
    params = spec.parameters()
    schema = SCHEMAS.get(spec.name)
    if schema is not None:
        known = {s.name for s in schema} | set(ROS_DECLARED)
        for key in params:
            if key not in known and not key.startswith("qos_overrides."):
                raise ConfigError(
                    spec.name,
                    key,
                    f"the node has no such parameter; its parameters: {sorted(known)}",
                )
        check_values(schema, params, spec.name)
    if spec.name in ("auv_plant", "depth_autopilot"):
        model = load_vehicle(params.get("vehicle_file") or config_dir / "vehicle.yaml")
    if spec.name == "depth_autopilot":
        design_file = params.get("autopilot_file") or config_dir / "autopilot.yaml"
        design = load_settings(design_file)

        check_observable(model, design.measured_states, design.disturbances, str(design_file))
        check_parameters(params, model, spec.name)
    if spec.name == "cage_target":
        make_motion(params, spec.name)
