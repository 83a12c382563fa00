"""Check that the running environment holds exactly what the given requirements pin.

Usage: python requirements/check_venv.py requirements/tools.txt requirements/test.txt

Every pinned package whose marker applies here must be installed at its pinned version, and
nothing else may be installed besides the project itself (editable) and the venv's own pip.
Exits 1 with one line per difference. Reads the files with `packaging`, which the lock pins.
"""

from __future__ import annotations

import importlib.metadata
import sys
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

# Installed but not pinned, on purpose: the project (editable, from pyproject.toml) and the
# pip that `python -m venv` brings, which installs everything else.
UNPINNED = {"rabic-hil", "pip"}


def pinned_versions(paths: list[Path]) -> dict[str, str]:
    """The `name==version` pins of requirements files whose marker holds here, by canonical name."""
    pins: dict[str, str] = {}
    for path in paths:
        # A requirement continues over lines ending in a backslash (its hashes).
        text = path.read_text().replace("\\\n", " ")
        for line in text.splitlines():
            line = line.split("#", 1)[0].strip()
            if not line or line.startswith("-"):
                continue
            req = Requirement(line.split(" --hash", 1)[0])
            if req.marker is not None and not req.marker.evaluate():
                continue
            (spec,) = req.specifier
            if spec.operator != "==":
                raise SystemExit(f"{path}: {line!r} is not pinned with ==")
            pins[canonicalize_name(req.name)] = spec.version
    return pins


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__, file=sys.stderr)
        return 2
    pinned = pinned_versions([Path(a) for a in argv])
    installed = {canonicalize_name(d.metadata["Name"]): d.version for d in importlib.metadata.distributions()}
    problems = [
        f"{name}: pinned {version}, installed {installed.get(name, 'nothing')}"
        for name, version in sorted(pinned.items())
        if installed.get(name) != version
    ]
    problems += [
        f"{name} {version}: installed, pinned in none of {', '.join(argv)}"
        for name, version in sorted(installed.items())
        if name not in pinned and name not in UNPINNED
    ]
    if "rabic-hil" not in installed:
        problems.append("rabic-hil: not installed (make venv installs it editable)")
    for problem in problems:
        print(f"check_venv: {problem}", file=sys.stderr)
    if problems:
        print("check_venv: .venv differs from the lock; rebuild it: make clean venv", file=sys.stderr)
        return 1
    print(f"check_venv: {len(pinned)} pinned packages installed at their pinned versions, nothing else")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
