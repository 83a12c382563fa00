"""The dependency graph of the project's packages: one way, no circles, the roof on top.

Every import of every module counts, the ones inside functions too (a lazy import is still
a dependency). ``ALLOWED`` is the design (README "How the parts fit"); a package may import
only the packages listed for it.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

ALLOWED: dict[str, set[str]] = {
    "rabic_contract": set(),
    "controller_service": {"rabic_contract"},
    "robot_runtime": {"rabic_contract"},
    "robot_emulator": {"rabic_contract"},
    "rabic_recorder": {"rabic_contract"},
    "rabic_scenarios": {"rabic_contract", "controller_service", "robot_emulator"},
    "franka_bridge": {"rabic_contract", "robot_runtime"},
    "dashboard": {"rabic_contract", "rabic_scenarios", "robot_emulator"},
    "rabic_foxglove": {"rabic_contract", "rabic_scenarios", "robot_emulator"},
    "rabic_cli": {
        "rabic_contract",
        "controller_service",
        "robot_runtime",
        "robot_emulator",
        "rabic_recorder",
        "rabic_scenarios",
        "franka_bridge",
        "dashboard",
        "rabic_foxglove",
    },
}
PACKAGES = set(ALLOWED)


def _module_name(path: Path) -> str:
    rel = path.relative_to(REPO).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """Every project module imported anywhere in ``path`` (absolute imports)."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return {m for m in out if m.split(".")[0] in PACKAGES}


def _graph() -> dict[str, set[str]]:
    modules = {
        _module_name(p): p for pkg in PACKAGES for p in (REPO / pkg).rglob("*.py") if ".venv" not in p.parts
    }
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        graph[name] = {m for m in _imports(path) if m in modules and m != name}
    return graph


def test_packages_import_only_the_layers_below() -> None:
    bad = []
    for module, deps in _graph().items():
        pkg = module.split(".")[0]
        for dep in deps:
            dep_pkg = dep.split(".")[0]
            if dep_pkg != pkg and dep_pkg not in ALLOWED[pkg]:
                bad.append(f"{module} imports {dep}")
    assert not bad, "\n".join(sorted(bad))


def test_nothing_imports_the_cli() -> None:
    users = sorted(
        m
        for m, deps in _graph().items()
        if not m.startswith("rabic_cli") and any(d.startswith("rabic_cli") for d in deps)
    )
    assert not users, users


def test_the_design_is_a_dag() -> None:
    state: dict[str, int] = {}

    def visit(p: str) -> None:
        assert state.get(p) != 1, f"circle through {p}"
        if state.get(p) == 2:
            return
        state[p] = 1
        for q in ALLOWED[p]:
            visit(q)
        state[p] = 2

    for p in ALLOWED:
        visit(p)


def test_no_import_circles_between_modules() -> None:
    graph = _graph()
    path: list[str] = []
    state: dict[str, int] = {}

    def visit(m: str) -> None:
        if state.get(m) == 1:
            cycle = [*path[path.index(m) :], m]
            pytest.fail("import circle: " + " -> ".join(cycle))
        if state.get(m) == 2:
            return
        state[m] = 1
        path.append(m)
        for d in sorted(graph[m]):
            # importing a package's submodule runs the package's __init__ first: a module's
            # own package (__init__ importing nothing of its submodules here) is no edge back
            if not m.startswith(d + "."):
                visit(d)
        path.pop()
        state[m] = 2

    for m in sorted(graph):
        visit(m)


def test_the_bridge_and_the_robot_runtime_load_no_mujoco() -> None:
    """A robot PC with pylibfranka and no MuJoCo runs the bridge: importing it, the robot-side
    runtime and its command line must not load MuJoCo (nor pylibfranka before a robot is
    connected)."""
    code = (
        "import sys\n"
        "import franka_bridge, franka_bridge.cli, franka_bridge.bridge, franka_bridge.service\n"
        "import franka_bridge.franka_backend, franka_bridge.shaping, franka_bridge.supervisor\n"
        "import robot_runtime.endpoint, robot_runtime.loop, robot_runtime.deadline\n"
        "import robot_runtime.lease, robot_runtime.safety, rabic_contract.limits\n"
        "loaded = {'mujoco', 'pylibfranka', 'viser', 'matplotlib'} & {m.split('.')[0] for m in sys.modules}\n"
        "assert not loaded, loaded\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_building_the_cli_parser_loads_no_heavy_dependency() -> None:
    """`rabic --help` and every subcommand's parser come up without MuJoCo, viser,
    matplotlib, Playwright, pylibfranka or foxglove-sdk."""
    code = (
        "import sys\n"
        "import rabic_cli.main\n"
        "rabic_cli.main.build_parser()\n"
        "heavy = {'mujoco', 'viser', 'matplotlib', 'playwright', 'pylibfranka', 'franky_sim', 'foxglove'}\n"
        "loaded = heavy & {m.split('.')[0] for m in sys.modules}\n"
        "assert not loaded, loaded\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
