"""The contract package is the floor: it imports no other project package.

The wire codec, keys and clocks also import without zenoh, so pure code (the control
math, offline tools) can use the message types with no network stack loaded.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import rabic_contract

PACKAGE_DIR = Path(rabic_contract.__file__).parent
PROJECT_PACKAGES = {
    "controller_service",
    "robot_emulator",
    "rabic_scenarios",
    "rabic_cli",
    "dashboard",
    "franka_bridge",
}
ALLOWED_THIRD_PARTY = {"numpy", "msgpack", "zenoh"}


def imported_roots(path: Path) -> set[str]:
    roots = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            roots |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
    return roots


def test_contract_modules_import_only_the_floor() -> None:
    for path in sorted(PACKAGE_DIR.glob("*.py")):
        third_party = imported_roots(path) - set(sys.stdlib_module_names) - {"rabic_contract"}
        assert third_party <= ALLOWED_THIRD_PARTY, (path.name, third_party)
        assert not imported_roots(path) & PROJECT_PACKAGES, path.name


def test_codec_imports_without_zenoh() -> None:
    code = (
        "import sys\n"
        "import rabic_contract.codec, rabic_contract.keys, rabic_contract.clock\n"
        f"bad = {{'zenoh', 'mujoco', 'viser'}} | set({sorted(PROJECT_PACKAGES)!r})\n"
        "loaded = bad.intersection(m.split('.')[0] for m in sys.modules)\n"
        "assert not loaded, loaded\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
