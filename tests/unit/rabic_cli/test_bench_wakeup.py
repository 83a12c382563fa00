"""`rabic bench wakeup`: the figures per load, written; bad requests refused with nothing written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rabic_cli.main import main


def test_writes_the_wakeup_lateness_idle_and_under_each_load(tmp_path: Path) -> None:
    out = tmp_path / "wakeup.json"
    assert main(["bench", "wakeup", "--seconds", "0.4", "--loads", "spin,write", "--json", str(out)]) == 0
    got = json.loads(out.read_text())
    assert {"idle", "spin", "write", "kernel_preemption", "cpu"} <= set(got) and "mmap" not in got
    for kind in ("idle", "spin", "write"):
        fig = got[kind]
        assert fig["wakeups"] == 400, fig
        assert 0.0 <= fig["p50_us"] <= fig["p99_us"] <= fig["p999_us"] <= fig["max_us"], fig
        assert fig["over_500us"] <= fig["over_200us"] <= fig["wakeups"], fig


@pytest.mark.parametrize(
    ("argv", "word"),
    [(["--loads", "spin,fork"], "--loads"), (["--seconds", "0"], "--seconds"), (["--cpu", "999"], "--cpu")],
)
def test_a_bad_request_is_refused_and_nothing_is_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], word: str
) -> None:
    out = tmp_path / "wakeup.json"
    assert main(["bench", "wakeup", *argv, "--json", str(out)]) == 2
    assert word in capsys.readouterr().err and not out.exists()
