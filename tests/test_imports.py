"""Every module of the six packages imports; the import graph has no cycle and no import inside a function.

The graph is read from the source with ``ast`` (no import needed): an edge A → B for every
``import B`` / ``from B import x`` in module A, wherever it stands. The only imports allowed
inside a function are of the optional heavy modules of :data:`LAZY_ALLOWED`; the only
``importlib.import_module`` calls are those of :data:`BY_NAME`.
"""

from __future__ import annotations

import ast
import importlib
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import CONFIG_DIR, REPO

from auv_ros.paths import CONFIG_ENV, default_config_dir

PACKAGES = [
    "auv_ros",
    "auv_dynamics",
    "auv_controllers",
    "auv_cage_target",
    "auv_sim",
    "auv_bringup",
]
LAZY_ALLOWED = ("matplotlib",)
"""Modules (and their submodules) that may be imported inside a function: optional and slow
(about 0.5 s), only the figures need them."""
BY_NAME = {
    "auv_bringup.cli": "the sub-command's module, once the signal handlers are in place",
    "auv_ros.entry": "the node's module, under a KeyboardInterrupt guard",
    "auv_bringup.tools.msgutil": "the message class of a type string (nav_msgs/msg/Odometry)",
}
"""Modules that import a module by name, and what they import."""


def _modules():
    for name in PACKAGES:
        package = importlib.import_module(name)
        yield name
        for info in pkgutil.walk_packages(package.__path__, prefix=name + "."):
            yield info.name


def _sources() -> dict[str, Path]:
    """Module name → source file of every module of :data:`PACKAGES` in the source tree."""
    found = {}
    for package in PACKAGES:
        root = REPO / "src" / package
        for path in sorted((root / package).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


def _imported(node: ast.Import | ast.ImportFrom, modules: dict[str, Path]) -> list[str]:
    """The project modules an import statement loads (``from pkg import module`` counts the module)."""
    if isinstance(node, ast.Import):
        names = [alias.name for alias in node.names]
    else:
        assert node.level == 0, "relative imports are not used in this project"
        names = [
            f"{node.module}.{alias.name}"
            if f"{node.module}.{alias.name}" in modules
            else node.module
            for alias in node.names
        ]
    out = []
    for name in names:
        while name not in modules and "." in name:
            name = name.rsplit(".", 1)[0]
        if name in modules:
            out.append(name)
    return out


def _function_imports(tree: ast.Module) -> list[ast.Import | ast.ImportFrom]:
    found = {}
    for function in ast.walk(tree):
        if isinstance(function, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for node in ast.walk(function):
                if isinstance(node, (ast.Import, ast.ImportFrom)):
                    found[id(node)] = node
    return list(found.values())


def _import_graph() -> dict[str, set[str]]:
    modules = _sources()
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, path in modules.items():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                graph[name].update(m for m in _imported(node, modules) if m != name)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as [a, b, ..., a], or None (depth-first search)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt) :] + [nxt]
            if nxt not in state:
                cycle = visit(nxt)
                if cycle:
                    return cycle
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            cycle = visit(node)
            if cycle:
                return cycle
    return None


@pytest.mark.parametrize("module", sorted(_modules()))
def test_module_imports(module):
    importlib.import_module(module)


def test_the_source_tree_and_the_installed_modules_are_the_same_set():
    assert set(_sources()) == set(_modules())


def test_the_import_graph_has_no_cycle():
    graph = _import_graph()
    assert sum(len(edges) for edges in graph.values()) > 100  # the graph was read
    assert find_cycle(graph) is None, " → ".join(find_cycle(graph))


def test_the_cycle_check_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_no_import_inside_a_function_but_the_optional_heavy_modules():
    offending = []
    for name, path in _sources().items():
        for node in _function_imports(ast.parse(path.read_text(), str(path))):
            imported = (
                [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module]
            )
            if not all(
                m == lazy or m.startswith(lazy + ".") for m in imported for lazy in LAZY_ALLOWED
            ):
                offending.append(f"{path.relative_to(REPO)}:{node.lineno}: {ast.unparse(node)}")
    assert not offending, "imports inside functions:\n" + "\n".join(offending)


def test_modules_are_imported_by_name_only_where_listed():
    users = set()
    for name, path in _sources().items():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Attribute) and node.attr == "import_module":
                users.add(name)
    assert users == set(BY_NAME)


def test_config_is_found_through_the_ament_index_in_the_source_tree(monkeypatch):
    """``make setup`` links share/auv_bringup/config to the source tree's config/."""
    monkeypatch.delenv(CONFIG_ENV, raising=False)
    assert default_config_dir().resolve() == CONFIG_DIR.resolve()
    assert (default_config_dir() / "vehicle.yaml").is_file()
    monkeypatch.setenv(CONFIG_ENV, "/elsewhere")
    assert default_config_dir() == Path("/elsewhere")


def test_core_has_no_rclpy():
    """The functional core (model, designs, laws, wave model, simulation) never imports rclpy,
    nor do ``auv launch`` and ``auv --help``."""
    core = [
        "auv_dynamics.model",
        "auv_dynamics.dynamics",
        "auv_dynamics.integrators",
        "auv_dynamics.plant",
        "auv_dynamics.odometry",
        "auv_controllers.design",
        "auv_controllers.laws",
        "auv_controllers.autopilot",
        "auv_controllers.estimator",
        "auv_controllers.reference",
        "auv_cage_target.motions",
        "auv_cage_target.sea_state",
        "auv_sim.simulation",
        "auv_sim.montecarlo",
        "auv_sim.metrics",
        # the graph's starter and the command line: they start processes, never rclpy
        "auv_bringup.launcher",
        "auv_bringup.cli",
    ]
    code = (
        "import sys\n" + "".join(f"import {m}\n" for m in core) + "print('rclpy' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
