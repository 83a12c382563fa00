"""`rabic sweep` with real processes: the local pool and a real local Ray cluster give the same
results; a killed Ray worker's run is retried; Ctrl-C then ``--resume`` runs only what is
left; bad axes write nothing; a sweep point is the `rabic scenario run` of its values.

Runs are short (1.2-2 s of simulated time: the WMM's arm reaches the box at 1.15 s), so the
claims are not the point here; thresholds are counts and equalities.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import psutil
import pytest

from rabic_contract.proc import Child, free_ports, rabic_argv
from tests.integration.conftest import wait_for

pytestmark = pytest.mark.integration

AXES = ["--set", "scene.red_box_mass_kg=[5, 20]", "--set", "scene.red_box_solref=[[0.08, 1], [0.1, 1]]"]
GRID = ["A.3:B.3", *AXES, "--set", "duration=[1.3]", "--metrics-only"]
N_RUNS = 8  # 2 x 2 points x 2 scenarios
WALL_FIELDS = ("wall_s", "realtime_factor")


def sweep(
    *args: str, timeout_s: float = 600.0, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        rabic_argv("sweep", *args),
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
        env={**os.environ, **(env or {})},
    )


def rows(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def without_wall(rs: list[dict[str, str]]) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rs]


def metrics_of(path: Path) -> dict[str, Any]:
    m: dict[str, Any] = json.loads(path.read_text())
    for k in WALL_FIELDS:
        m.pop(k)
    return m


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("local") / "sweep"
    res = sweep(*GRID, "--out", str(out), "--workers", "2")
    assert res.returncode == 0, res.stderr[-3000:]
    return out


def test_local_sweep_outputs(local_sweep: Path) -> None:
    rs = rows(local_sweep / "results.csv")
    assert len(rs) == N_RUNS and {r["status"] for r in rs} == {"ok"}
    assert len(list((local_sweep / "runs").glob("*/metrics.json"))) == N_RUNS
    claims = rows(local_sweep / "claims.csv")
    assert len(claims) == 4 and {c["rabic_presses_less_than_pd"] for c in claims} <= {"true", "false"}
    report = (local_sweep / "report.md").read_text()
    assert "rabic_presses_less_than_pd" in report and "rabic sweep A.3:B.3" in report
    assert (local_sweep / "sweep_post_impact_mean_force_N.png").stat().st_size > 1000  # 2-axis heat map


def test_sweep_point_is_the_scenario_run_of_its_values(local_sweep: Path, tmp_path: Path) -> None:
    row = next(r for r in rows(local_sweep / "results.csv") if r["scenario"] == "B.3" and r["point"] == "1")
    sets = [
        f"scene.red_box_mass_kg={row['scene.red_box_mass_kg']}",
        f"scene.red_box_solref={row['scene.red_box_solref']}",
        "duration=1.3",
    ]
    cmd = rabic_argv("scenario", "run", "B.3", "--out", str(tmp_path), "--metrics-only")
    for s in sets:
        cmd += ["--set", s]
    subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=True)
    single = (tmp_path / "B.3" / "metrics.json").read_text().splitlines()
    swept = (local_sweep / "runs" / row["run_id"] / "metrics.json").read_text().splitlines()
    # the same file, line for line, but for the wall-clock figures
    keep = [
        i
        for i, line in enumerate(single)
        if not line.strip().startswith(tuple(f'"{k}"' for k in WALL_FIELDS))
    ]
    assert len(single) == len(swept)
    assert [single[i] for i in keep] == [swept[i] for i in keep]
    assert json.loads("\n".join(single))["config_hash"] == row["config_hash"]


# --- Ray ----------------------------------------------------------------------------------

RAY_ENV = {
    # Ray's own address detection would advertise the machine's LAN address: this makes it
    # loopback, with --node-ip-address 127.0.0.1
    "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
    # a loaded 2-core machine starts the agents slowly (Ray's 30 s default fails under load)
    "RAY_raylet_start_wait_time_s": "180",
    "RAY_agent_register_timeout_ms": "180000",
    "RAY_USAGE_STATS_ENABLED": "0",
}


@pytest.fixture(scope="module")
def ray_env(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """:data:`RAY_ENV` plus this cluster's own authentication token: Ray (2.61 here) starts
    a head only with token authentication, and its servers bind every interface, so the
    token is what keeps other machines out; the driver and the workers read the same file."""
    token = tmp_path_factory.mktemp("ray-auth") / "auth_token"
    token.write_text(secrets.token_hex(32))
    token.chmod(0o600)
    return {**RAY_ENV, "RAY_AUTH_TOKEN_PATH": str(token)}


@pytest.fixture(scope="module")
def ray_cluster(tmp_path_factory: pytest.TempPathFactory, ray_env: dict[str, str]) -> Iterator[str]:
    """A real one-node Ray cluster on loopback (`ray start --head --block`), torn down with
    every process it started (found as its descendants), also when a test fails."""
    pytest.importorskip("ray", reason="ray is in the test extra (pip install -e '.[test]')")
    ray_cli = shutil.which("ray", path=str(Path(sys.executable).parent)) or shutil.which("ray")
    assert ray_cli, "the ray command is not installed"
    # every component's port at once: one by one, two of them once got the same port
    gcs_port, dash, node, objects, agent, agent_grpc, env_agent, metrics = free_ports(8)
    temp_dir = Path("/tmp") / f"rabic-ray-{os.getpid()}"  # short: Ray's socket paths have a length limit
    log = tmp_path_factory.mktemp("ray") / "ray-head.log"
    # workers run this checkout whether or not it is installed
    pythonpath = os.pathsep.join(
        p for p in (str(Path(__file__).resolve().parents[2]), os.environ.get("PYTHONPATH")) if p
    )
    argv = [
        ray_cli, "start", "--head", "--block", "--node-ip-address", "127.0.0.1",
        "--port", str(gcs_port), "--num-cpus", "2", "--include-dashboard=false",
        "--dashboard-port", str(dash),
        "--node-manager-port", str(node), "--object-manager-port", str(objects),
        "--dashboard-agent-listen-port", str(agent), "--dashboard-agent-grpc-port", str(agent_grpc),
        "--runtime-env-agent-port", str(env_agent), "--metrics-export-port", str(metrics),
        "--disable-usage-stats", "--temp-dir", str(temp_dir),
    ]  # fmt: skip
    head = Child("ray-head", argv, log, env={**ray_env, "PYTHONPATH": pythonpath}).start()
    seen: dict[int, psutil.Process] = {}

    def descendants() -> None:
        try:
            for p in psutil.Process(head.pid).children(recursive=True):
                seen.setdefault(p.pid, p)
        except psutil.NoSuchProcess:
            pass

    try:
        head.wait_for("Ray runtime started", timeout_s=240)
        descendants()
        yield f"127.0.0.1:{gcs_port}"
    finally:
        descendants()
        head.stop(timeout_s=30)
        for p in seen.values():  # only what this cluster started
            with contextlib.suppress(psutil.NoSuchProcess):
                p.kill()
        psutil.wait_procs(list(seen.values()), timeout=10)
        shutil.rmtree(temp_dir, ignore_errors=True)


def test_ray_cluster_gives_the_local_results(
    local_sweep: Path, ray_cluster: str, ray_env: dict[str, str], tmp_path: Path
) -> None:
    out = tmp_path / "ray"
    res = sweep(*GRID, "--out", str(out), "--engine", "ray", "--address", ray_cluster, env=ray_env)
    assert res.returncode == 0, res.stderr[-3000:]
    assert without_wall(rows(out / "results.csv")) == without_wall(rows(local_sweep / "results.csv"))
    assert (out / "claims.csv").read_text() == (local_sweep / "claims.csv").read_text()
    for path in (local_sweep / "runs").glob("*/metrics.json"):
        assert metrics_of(out / "runs" / path.parent.name / "metrics.json") == metrics_of(path)


def _ray_task_processes() -> list[psutil.Process]:
    out = []
    for p in psutil.process_iter(["cmdline"]):
        cmd = p.info["cmdline"] or []
        if cmd and cmd[0].startswith("ray::execute"):
            out.append(p)
    return out


def test_killed_ray_worker_run_is_retried(ray_cluster: str, ray_env: dict[str, str], tmp_path: Path) -> None:
    out = tmp_path / "ray-kill"
    args = [
        "B.3",
        "--set",
        "scene.red_box_mass_kg=[5, 10, 15, 20]",
        "--set",
        "duration=[2.0]",
        "--metrics-only",
    ]
    proc = Child(
        "sweep", rabic_argv("sweep", *args, "--out", str(out), "--engine", "ray", "--address", ray_cluster),
        tmp_path / "sweep.log",
        env=ray_env,
    ).start()  # fmt: skip
    try:
        victim = wait_for(_ray_task_processes, 300, "a Ray worker running a sweep task", poll_s=0.05)[0]
        victim.kill()
        assert proc.wait(600) == 0, proc.output()[-3000:]
    finally:
        proc.stop()
    rs = rows(out / "results.csv")
    assert len(rs) == 4 and {r["status"] for r in rs} == {"ok"}
    assert len(list((out / "runs").glob("*/metrics.json"))) == 4


# --- Ctrl-C and resume, bad axes ----------------------------------------------------------


def test_sigint_then_resume_runs_only_what_is_left(tmp_path: Path) -> None:
    out = tmp_path / "sw"
    args = ["B.3", "--set", "scene.red_box_mass_kg=[4, 8, 12, 16, 20]", "--set", "duration=[1.3]"]
    args += ["--metrics-only", "--out", str(out), "--workers", "1"]
    # started as a shell starts a background job (`rabic sweep ... &`): with SIGINT ignored,
    # which Python keeps unless the program installs its own handler
    ignoring_sigint = ["/bin/sh", "-c", 'trap "" INT; exec "$0" "$@"']
    proc = Child("sweep", [*ignoring_sigint, *rabic_argv("sweep", *args)], tmp_path / "sweep.log").start()
    try:
        wait_for(lambda: list(out.glob("runs/*/metrics.json")), 300, "the first run's metrics")
        proc.signal(signal.SIGINT)
        assert proc.wait(300) == 130, proc.output()[-3000:]
    finally:
        proc.stop()
    assert "--resume" in proc.output()
    done = {p: p.stat().st_mtime_ns for p in out.glob("runs/*/metrics.json")}
    assert 1 <= len(done) < 5, proc.output()[-2000:]
    res = sweep(*args, "--resume")
    assert res.returncode == 0, res.stderr[-3000:]
    assert f"{len(done)} already done, {5 - len(done)} to run" in res.stdout
    assert len(list(out.glob("runs/*/metrics.json"))) == 5
    assert {p: p.stat().st_mtime_ns for p in done} == done  # not run again
    statuses = [r["status"] for r in rows(out / "results.csv")]
    assert statuses.count("skipped") == len(done) and statuses.count("ok") == 5 - len(done)


@pytest.mark.parametrize(
    ("axis", "says"),
    [
        ("scene.red_box_mas_kg=[5]", "red_box_mass_kg"),  # a typo: the fields are listed
        ("scene.red_box_mass_kg=[]", "empty list"),
        ("params.k1=[[1, 2]]", "9 numbers"),
    ],
)
def test_bad_axes_write_nothing(tmp_path: Path, axis: str, says: str) -> None:
    out = tmp_path / "never"
    res = sweep("A.3:B.3", "--set", axis, "--out", str(out), timeout_s=120)
    assert res.returncode == 2 and says in res.stderr, res.stderr
    assert axis.split("=")[0].rstrip("*") in res.stderr
    assert not out.exists()
