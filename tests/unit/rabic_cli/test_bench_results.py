"""The loop benchmarks' shared pieces: the loop processes' options and the figures read
from the emulator's and the controller's ``--stats`` files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rabic_cli.bench.results import LoopBenchConfig, controller_stats_path, loop_children, loop_figures
from rabic_cli.common import loop_rt_argv


def test_the_loop_processes_options_follow_rt_and_idle_poll() -> None:
    assert loop_rt_argv(True) == (["--rt", "--cpus", "1"], ["--rt", "--cpus", "0"])
    emu, ctl = loop_rt_argv(True, idle_poll=False)
    assert emu[-1] == ctl[-1] == "--no-idle-poll"
    assert loop_rt_argv(False, idle_poll=False) == (["--no-rt"], ["--no-rt"])


def test_the_controller_writes_its_step_times_next_to_the_emulators_stats(tmp_path: Path) -> None:
    stats = tmp_path / "stats.npz"
    emu, ctl = loop_children(LoopBenchConfig(idle_poll=False), "tcp/127.0.0.1:7447", stats)
    assert emu.argv[emu.argv.index("--stats") + 1] == str(stats)
    assert ctl.argv[ctl.argv.index("--stats") + 1] == str(controller_stats_path(stats))
    assert "--no-idle-poll" in emu.argv and "--no-idle-poll" in ctl.argv
    _, ctl_nostats = loop_children(LoopBenchConfig(), "tcp/127.0.0.1:7447", None)
    assert "--stats" not in ctl_nostats.argv and "--no-idle-poll" not in ctl_nostats.argv


def _emulator_stats(path: Path) -> None:
    counters = {
        "cycles": 1000,
        "misses": 2,
        "stale": 1,
        "rejected": {},
        "consecutive_misses_max": 1,
        "success_rate_min": 0.99,
        "reflex_trips": 0,
    }
    np.savez(
        path,
        rtt_us=np.linspace(300.0, 500.0, 1000),
        jitter_us=np.zeros(1000),
        miss_ns=np.array([5, 9], dtype=np.int64),
        counters=np.array(json.dumps(counters)),
    )


def test_loop_figures_read_the_controller_step_when_there_is_one(tmp_path: Path) -> None:
    stats = tmp_path / "stats.npz"
    _emulator_stats(stats)
    fig = loop_figures(stats)
    assert fig["controller_step_us"] is None  # no controller file: said, not made up
    assert fig["cycles"] == 1000 and fig["misses"] == 2 and fig["rtt_us"]["p50"] == 400.0
    np.savez(controller_stats_path(stats), step_us=np.array([100.0, 150.0, 200.0, 900.0]))
    step = loop_figures(stats)["controller_step_us"]
    assert step["count"] == 4 and step["p50"] == 175.0 and step["max"] == 900.0
