"""`rabic bench controller`: the figures it writes, and a bad gap refused."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rabic_cli.main import main


def test_writes_a_median_and_p99_per_controller_and_dof_with_an_idle_gap(tmp_path: Path) -> None:
    out = tmp_path / "controller.json"
    argv = ["bench", "controller", "--iterations", "300", "--idle-gap-us", "200", "--json", str(out)]
    assert main(argv) == 0
    got = json.loads(out.read_text())
    assert set(got) == {"rabic", "pd"} and all(set(got[k]) == {"7", "9"} for k in got)
    for per_dof in got.values():
        for fig in per_dof.values():
            assert 0.0 < fig["median_us"] <= fig["p99_us"] < 100_000.0, fig


def test_a_negative_idle_gap_is_refused_and_nothing_is_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "controller.json"
    assert main(["bench", "controller", "--idle-gap-us", "-5", "--json", str(out)]) == 2
    assert "--idle-gap-us" in capsys.readouterr().err
    assert not out.exists()
