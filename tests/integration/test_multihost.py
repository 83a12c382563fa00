"""Three hosts: the router, the robot PC and the controller PC, each in its own network
namespace, joined by veth pairs, with the access control and mutual TLS of ``deploy/``.

::

    robot ns                     router ns                      controller ns
    uplink 10.77.1.2 ──veth── to-robot 10.77.1.1
                                 to-ctl  10.77.2.1 ──veth── uplink 10.77.2.2
    emulator (robot)             rabic router                   controller, viewer probe

The robot and the controller have no route to each other: everything passes the router
(client mode), so its access control and TLS apply to every message. Proved here:

- lock-step: a scenario across the three hosts gives the in-process run's metrics;
- real time: for a few seconds the robot runs on its 1 kHz clock under the remote
  controller (it holds the lease, its commands are applied), and a viewer on the
  controller PC receives the robot's health throughout;
- the systemd units of ``deploy/systemd`` start valid command lines and pass
  ``systemd-analyze verify`` (these two need no root).

Addresses exist only inside the namespaces this module creates (named
``rabic-mh-PID-RANDOM-ROLE``; stale ones of dead runs are removed first); the namespaces,
their veths and every process are removed at teardown, also on failure.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from rabic_contract.codec import decode_health
from rabic_contract.messages import HealthMsg
from rabic_scenarios.catalog import get_scenario
from rabic_scenarios.lockstep import SideLaunch, run_over_zenoh
from rabic_scenarios.runner import RunOptions, run_inprocess
from tests.integration.conftest import Proc, wait_for
from tests.integration.secure_site import SecureSite, start_rabic

pytestmark = pytest.mark.integration

NS_PREFIX = "rabic-mh"
ROUTER_ROBOT_SIDE = "10.77.1.1"
ROBOT_ADDR = "10.77.1.2"
ROUTER_CONTROLLER_SIDE = "10.77.2.1"
CONTROLLER_ADDR = "10.77.2.2"
PORT = 7447
REALTIME_S = 3.0
"""How long the real-time part runs (≈ 30 health messages at ~10 Hz)."""


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20, check=check)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _our_namespaces() -> list[str]:
    lines = _ip("netns", "list").stdout.splitlines()
    return [line.split()[0] for line in lines if line.startswith(f"{NS_PREFIX}-")]


def _remove_namespace(name: str) -> None:
    """Stop what still runs in ``name`` (only processes of these tests run there), delete it."""
    pids = [int(p) for p in _ip("netns", "pids", name, check=False).stdout.split()]
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for pid in pids:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, sig)
        deadline = time.monotonic() + 5.0
        while any(_pid_alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.05)
    _ip("netns", "del", name, check=False)


def _remove_stale() -> None:
    """Namespaces left by runs whose pytest process is gone (killed, crashed)."""
    for name in _our_namespaces():
        parts = name.split("-")
        if len(parts) >= 3 and parts[2].isdigit() and not _pid_alive(int(parts[2])):
            _remove_namespace(name)


def _link(ns_a: str, dev_a: str, addr_a: str, ns_b: str, dev_b: str, addr_b: str) -> None:
    """A veth pair created directly inside the two namespaces (never in the host's)."""
    _ip("-n", ns_a, "link", "add", dev_a, "type", "veth", "peer", "name", dev_b, "netns", ns_b)
    for ns, dev, addr in ((ns_a, dev_a, addr_a), (ns_b, dev_b, addr_b)):
        _ip("-n", ns, "addr", "add", f"{addr}/24", "dev", dev)
        _ip("-n", ns, "link", "set", dev, "up")


@dataclass
class Hosts:
    """The three namespaces, the site's credentials and the processes started there."""

    router_ns: str
    robot_ns: str
    controller_ns: str
    site: SecureSite
    log_dir: Path
    procs: list[Proc] = field(default_factory=list)

    robot_connect = f"tls/{ROUTER_ROBOT_SIDE}:{PORT}"
    controller_connect = f"tls/{ROUTER_CONTROLLER_SIDE}:{PORT}"

    @staticmethod
    def prefix(ns: str) -> tuple[str, ...]:
        """Run a command in namespace ``ns``."""
        return ("ip", "netns", "exec", ns)

    def start(self, ns: str, name: str, argv: Sequence[str], module: str = "rabic_cli.main") -> Proc:
        """Start ``python -m MODULE ARGV`` in ``ns``; stopped at teardown."""
        proc = start_rabic(name, argv, self.log_dir, self.prefix(ns), module)
        self.procs.append(proc)
        return proc


@pytest.fixture(scope="module")
def hosts(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Hosts]:
    if os.geteuid() != 0:
        pytest.skip("needs root: creates network namespaces and veth pairs (ip netns)")
    if shutil.which("ip") is None:
        pytest.skip("needs iproute2's `ip` (deploy/install-system-deps.sh installs it)")
    _remove_stale()
    tag = f"{NS_PREFIX}-{os.getpid()}-{secrets.token_hex(3)}"
    names = {role: f"{tag}-{role}" for role in ("router", "robot", "controller")}
    created: list[str] = []
    procs: list[Proc] = []
    try:
        for name in names.values():
            _ip("netns", "add", name)
            created.append(name)
            _ip("-n", name, "link", "set", "lo", "up")
        _link(names["router"], "to-robot", ROUTER_ROBOT_SIDE, names["robot"], "uplink", ROBOT_ADDR)
        _link(
            names["router"], "to-ctl", ROUTER_CONTROLLER_SIDE, names["controller"], "uplink", CONTROLLER_ADDR
        )
        work = tmp_path_factory.mktemp("multihost")
        site = SecureSite.create(work, [f"IP:{ROUTER_ROBOT_SIDE}", f"IP:{ROUTER_CONTROLLER_SIDE}"])
        hosts = Hosts(names["router"], names["robot"], names["controller"], site, work, procs)
        router = hosts.start(
            hosts.router_ns,
            "router",
            site.router_argv(hosts.robot_connect, hosts.controller_connect),
        )
        router.wait_output("listening on", 20.0)
        yield hosts
    finally:
        for proc in reversed(procs):
            proc.stop()
        for name in created:
            _remove_namespace(name)
    assert not [n for n in _our_namespaces() if n.startswith(tag)], "namespaces left behind"


def test_namespaces_are_separate_hosts(hosts: Hosts) -> None:
    """The robot and the controller PC reach the router only; nothing leaked to the host."""
    for ns in (hosts.robot_ns, hosts.controller_ns):
        routes = _ip("-n", ns, "route", "show").stdout
        assert "default" not in routes, routes
    host_links = _ip("-o", "link", "show").stdout
    assert "to-robot" not in host_links and "to-ctl" not in host_links


def test_lockstep_across_hosts_equals_inprocess(hosts: Hosts) -> None:
    scenario = get_scenario("D")
    opts = RunOptions(duration_s=1.0, write_outputs=False)
    expected = run_inprocess(scenario, None, opts)
    site = hosts.site
    got = run_over_zenoh(
        scenario,
        None,
        opts,
        emulator=SideLaunch(
            hosts.prefix(hosts.robot_ns), tuple(site.client_argv("robot", hosts.robot_connect))
        ),
        controller=SideLaunch(
            hosts.prefix(hosts.controller_ns),
            tuple(site.client_argv("controller", hosts.controller_connect)),
        ),
        timeout_s=90.0,
    )
    print(f"lock-step across hosts: {got['steps']} steps in {got['wall_s']:.2f} s")
    for key in ("wall_s", "realtime_factor", "transport"):
        expected.pop(key)
        got.pop(key)
    assert got == expected


def _health(probe: Proc) -> list[HealthMsg]:
    out = []
    for line in probe.output().splitlines():
        with contextlib.suppress(ValueError):
            out.append(decode_health(bytes.fromhex(line.strip())))
    return out


def test_realtime_across_hosts_reports_health(hosts: Hosts) -> None:
    site = hosts.site
    emu = hosts.start(
        hosts.robot_ns, "emulator-rt", ["emulator", *site.client_argv("robot", hosts.robot_connect)]
    )
    emu.wait_output("emulator fr3", 30.0)
    probe = hosts.start(
        hosts.controller_ns,
        "viewer-probe",
        ["fr3", "60", *site.client_argv("viewer", hosts.controller_connect)],
        module="tests.integration.health_probe",
    )
    probe.wait_output("probe ready", 20.0)
    ctl = hosts.start(
        hosts.controller_ns,
        "controller-rt",
        [
            "controller",
            "--robot",
            "fr3",
            "--id",
            "ctl-pc",
            *site.client_argv("controller", hosts.controller_connect),
        ],
    )
    ctl.wait_output("controller 'ctl-pc'", 30.0)  # meta read and lease granted across the router
    n0 = len(_health(probe))
    wait_for(lambda: len(_health(probe)) >= n0 + int(REALTIME_S * 10), REALTIME_S * 4, "health at ~10 Hz")
    assert ctl.stop() == 0, ctl.output()
    assert emu.stop() == 0, emu.output()
    health = _health(probe)[n0:]
    first, last = health[0], health[-1]
    seqs = [h.seq for h in health]
    assert seqs == sorted(set(seqs)), "health arrives once each, in order"
    # ticks per second of the robot's own clock: paced by the 1 kHz grid, never faster
    # (5 % for the health messages' send jitter); the loop skips the ticks it falls more
    # than a period behind, which a starved 2-core VM does (~600/s seen), hence the low bound
    rate_hz = (last.tick - first.tick) / ((last.t_send_ns - first.t_send_ns) * 1e-9)
    assert 100.0 < rate_hz < 1050.0, f"robot ran at {rate_hz:.0f} ticks/s"
    held = [h for h in health if h.lease_holder == "ctl-pc"]
    assert held, "the remote controller held the lease"
    assert max(h.cycles for h in held) > 0, "its commands were applied (cycles run in move mode)"
    assert all(h.rejected == {} for h in health), "nothing else reached the command key"
    print(
        f"real time across hosts: {len(health)} health messages, {rate_hz:.0f} ticks/s, "
        f"cycles {last.cycles}, misses {last.misses}, stale {last.stale}, "
        f"success rate min {last.success_rate_min:.2f}, rtt p50 {last.rtt_us.p50_us:.0f} µs "
        f"p99 {last.rtt_us.p99_us:.0f} µs, mode {last.mode} {last.reflex_reason}"
    )


# ---------------------------------------------------------------- the service units

UNITS = ("rabic-router", "rabic-emulator", "rabic-controller", "rabic-dashboard")
SYSTEMD_DIR = Path(__file__).resolve().parents[2] / "deploy" / "systemd"


def _exec_start(unit: str) -> str:
    lines = (SYSTEMD_DIR / f"{unit}.service").read_text().splitlines()
    (line,) = [ln for ln in lines if ln.startswith("ExecStart=")]
    return line.removeprefix("ExecStart=")


def test_service_units_start_valid_commands() -> None:
    """Every unit's ExecStart, with the example environment file, is a valid `rabic` command
    line using the role's zenoh file; ordering and restart policies are set."""
    from rabic_cli.main import build_parser

    env = {}
    for line in (SYSTEMD_DIR / "rabic.env.example").read_text().splitlines():
        if line and not line.startswith("#"):
            key, _, value = line.partition("=")
            env[key] = value.split()
    roles = {"rabic-router": "router", "rabic-emulator": "robot", "rabic-controller": "controller"}
    roles["rabic-dashboard"] = "operator"
    for unit in UNITS:
        words = _exec_start(unit).split()
        argv = [a for w in words[1:] for a in (env[w[1:]] if w.startswith("$") else [w])]
        assert words[0] == "/opt/rabic-hil/.venv/bin/rabic"
        assert f"/etc/rabic/zenoh/{roles[unit]}.json5" in argv, unit
        ns = build_parser().parse_args(argv)
        assert ns.func is not None
        text = (SYSTEMD_DIR / f"{unit}.service").read_text()
        assert "Restart=" in text and "After=network-online.target" in text, unit
    assert "rabic-router.service" in (SYSTEMD_DIR / "rabic-controller.service").read_text()


def test_service_units_verify(tmp_path: Path) -> None:
    """`systemd-analyze verify` accepts the units (with the rabic of this checkout)."""
    if shutil.which("systemd-analyze") is None:
        pytest.skip("systemd-analyze not installed")
    rabic = Path(sys.executable).parent / "rabic"
    if not rabic.exists():
        pytest.skip(f"no rabic console script next to {sys.executable} (pip install -e .)")
    for unit in UNITS:
        text = (SYSTEMD_DIR / f"{unit}.service").read_text()
        (tmp_path / f"{unit}.service").write_text(text.replace("/opt/rabic-hil/.venv/bin/rabic", str(rabic)))
    done = subprocess.run(
        ["systemd-analyze", "verify", "--man=no", *(str(tmp_path / f"{u}.service") for u in UNITS)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    ours = [ln for ln in (done.stdout + done.stderr).splitlines() if str(tmp_path) in ln]
    assert done.returncode == 0 and not ours, done.stdout + done.stderr
