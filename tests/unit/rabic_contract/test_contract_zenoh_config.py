"""Zenoh options parse like zenoh's tools, and the default configuration really connects.

The session tests use real Zenoh sessions on loopback with a free hub port; they wait on
events with timeouts and close every session they open.
"""

from __future__ import annotations

import argparse
import json
import os
import selectors
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh
from contract_samples import DOF, free_tcp_port, sample_messages, sample_state

from rabic_contract import codec, keys
from rabic_contract.errors import ParameterError
from rabic_contract.messages import CommandMsg, MetaMsg, StateMsg
from rabic_contract.zenoh_config import (
    DEFAULT_HUB_ENDPOINT,
    LOOPBACK_ANY_PORT,
    REAL_TIME_QUEUE_BATCHES,
    SessionOpenError,
    ZenohOptions,
    add_zenoh_arguments,
    make_config,
    open_session,
    options_from_args,
    parse_cfg_item,
)

TIMEOUT_S = 10.0
REPO_ROOT = Path(__file__).resolve().parents[3]


def parse(argv: list[str], *, hub: bool = False) -> ZenohOptions:
    parser = argparse.ArgumentParser()
    add_zenoh_arguments(parser, hub=hub)
    return options_from_args(parser.parse_args(argv))


def conf_json(conf: zenoh.Config, key: str) -> object:
    return json.loads(conf.get_json(key))


# ---------------------------------------------------------------- options


def test_defaults() -> None:
    opts = parse([])
    assert opts == ZenohOptions()
    assert opts.hub is False
    assert opts.hub_endpoint == DEFAULT_HUB_ENDPOINT
    assert parse([], hub=True).hub is True


def test_all_options_parse() -> None:
    opts = parse(
        [
            "--mode", "client",
            "--connect", "tcp/10.0.0.1:7447",
            "--connect", "tcp/10.0.0.2:7447",
            "--listen", "tcp/127.0.0.1:9000",
            "--config", "/etc/zenoh.json5",
            "--cfg", "transport/unicast/max_links:2",
            "--cfg", 'connect/endpoints:["tcp/1.2.3.4:7447"]',
            "--hub", "tcp/127.0.0.1:9999",
        ]
    )  # fmt: skip
    assert opts.mode == "client"
    assert opts.connect == ("tcp/10.0.0.1:7447", "tcp/10.0.0.2:7447")
    assert opts.listen == ("tcp/127.0.0.1:9000",)
    assert opts.config_file == "/etc/zenoh.json5"
    assert opts.cfg == (
        ("transport/unicast/max_links", "2"),
        ("connect/endpoints", '["tcp/1.2.3.4:7447"]'),
    )
    assert opts.hub_endpoint == "tcp/127.0.0.1:9999"


@pytest.mark.parametrize(
    "argv", [["--mode", "bogus"], ["--cfg", "novalue"], ["--cfg", ":1"], ["--cfg", "key:"]]
)
def test_bad_options_are_argparse_errors(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        parse(argv)
    assert "error" in capsys.readouterr().err


def test_cfg_value_keeps_colons() -> None:
    assert parse_cfg_item("connect/endpoints:['tcp/127.0.0.1:7447']") == (
        "connect/endpoints",
        "['tcp/127.0.0.1:7447']",
    )
    with pytest.raises(ParameterError):
        parse_cfg_item("no-colon")


@pytest.mark.parametrize(
    "kwargs",
    [
        {"mode": "satellite"},
        {"connect": ("127.0.0.1:7447",)},
        {"listen": ("",)},
        {"hub_endpoint": "x"},
    ],
)
def test_invalid_options_are_rejected(kwargs: dict[str, Any]) -> None:
    with pytest.raises(ParameterError):
        ZenohOptions(**kwargs)


# ---------------------------------------------------------------- configuration


def test_default_config_is_loopback_peer_without_multicast() -> None:
    spoke = make_config(ZenohOptions())
    assert conf_json(spoke, "mode") == "peer"
    assert conf_json(spoke, "scouting/multicast/enabled") is False
    assert conf_json(spoke, "scouting/gossip/enabled") is True
    assert conf_json(spoke, "listen/endpoints") == [LOOPBACK_ANY_PORT]
    assert conf_json(spoke, "connect/endpoints") == [DEFAULT_HUB_ENDPOINT]
    hub = make_config(ZenohOptions(hub=True))
    assert conf_json(hub, "listen/endpoints") == [DEFAULT_HUB_ENDPOINT]
    assert conf_json(hub, "connect/endpoints") == []


def test_second_robot_listens_elsewhere_and_joins_the_hub() -> None:
    conf = make_config(ZenohOptions(hub=True, listen=("tcp/127.0.0.1:9001",)))
    assert conf_json(conf, "listen/endpoints") == ["tcp/127.0.0.1:9001"]
    assert conf_json(conf, "connect/endpoints") == [DEFAULT_HUB_ENDPOINT]


def test_client_mode_connects_only() -> None:
    conf = make_config(ZenohOptions(mode="client", connect=("tcp/10.0.0.1:7447",)))
    assert conf_json(conf, "mode") == "client"
    assert conf_json(conf, "connect/endpoints") == ["tcp/10.0.0.1:7447"]


def test_cfg_is_applied_last() -> None:
    conf = make_config(ZenohOptions(cfg=(("scouting/multicast/enabled", "true"), ("scouting/delay", "100"))))
    assert conf_json(conf, "scouting/multicast/enabled") is True
    assert conf_json(conf, "scouting/delay") == 100


def test_config_file_replaces_defaults_and_flags_override_it(tmp_path: Path) -> None:
    path = tmp_path / "zenoh.json5"
    path.write_text("{ mode: 'client', connect: { endpoints: ['tcp/10.1.1.1:7447'] }, // json5\n}")
    conf = make_config(ZenohOptions(config_file=str(path)))
    assert conf_json(conf, "mode") == "client"
    assert conf_json(conf, "connect/endpoints") == ["tcp/10.1.1.1:7447"]
    assert conf_json(conf, "scouting/multicast/enabled") is None  # zenoh's own default applies
    conf = make_config(ZenohOptions(config_file=str(path), mode="peer", connect=("tcp/10.2.2.2:7447",)))
    assert conf_json(conf, "mode") == "peer"
    assert conf_json(conf, "connect/endpoints") == ["tcp/10.2.2.2:7447"]


def test_bad_config_is_a_parameter_error(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match="config"):
        make_config(ZenohOptions(config_file=str(tmp_path / "missing.json5")))
    with pytest.raises(ParameterError, match="no/such/key"):
        make_config(ZenohOptions(cfg=(("no/such/key", "1"),)))
    with pytest.raises(ParameterError, match="mode"):
        make_config(ZenohOptions(cfg=(("mode", "'satellite'"),)))


# ---------------------------------------------------------------- real sessions


def hub_options(port: int, *, hub: bool = False) -> ZenohOptions:
    return ZenohOptions(hub_endpoint=f"tcp/127.0.0.1:{port}", hub=hub)


def put_until(event: threading.Event, put: Callable[[], None], timeout_s: float = TIMEOUT_S) -> bool:
    """Publish repeatedly until ``event`` is set (subscriptions take a moment to propagate)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        put()
        if event.wait(0.02):
            return True
    return False


def test_default_sessions_exchange_messages_and_mesh() -> None:
    """A hub and two spokes in one process: spoke → hub, and spoke → spoke through gossip."""
    port = free_tcp_port()
    k = keys.RobotKeys.for_robot("fr3")
    enc = codec.StateEncoder("fr3", DOF)
    with (
        open_session(hub_options(port, hub=True)) as hub,
        open_session(hub_options(port)) as ctl,
        open_session(hub_options(port)) as dash,
    ):
        at_ctl = threading.Event()
        at_dash = threading.Event()
        got: list[StateMsg] = []

        def on_state(sample: zenoh.Sample) -> None:
            got.append(codec.decode_state(sample.payload.to_bytes(), DOF))
            at_ctl.set()

        # keep references: an entity may be undeclared when its object is dropped
        sub_ctl = ctl.declare_subscriber(k.state, on_state)
        sub_dash = dash.declare_subscriber(k.telemetry, lambda _s: at_dash.set())
        assert put_until(at_ctl, lambda: hub.put(k.state, enc.encode(sample_state(), 7)))
        assert got[0].seq == 7
        assert got[0].robot_id == "fr3"
        telemetry = codec.encode_telemetry(sample_messages()["telemetry"])
        assert put_until(at_dash, lambda: ctl.put(k.telemetry, telemetry))
        # spokes link directly (gossip), they do not rely on the hub to forward
        end = time.monotonic() + TIMEOUT_S
        while str(dash.zid()) not in {str(z) for z in ctl.info.peers_zid()}:
            assert time.monotonic() < end, "the spokes never linked directly"
            time.sleep(0.01)
        sub_ctl.undeclare()
        sub_dash.undeclare()


def test_meta_queryable_and_liveliness_discovery() -> None:
    port = free_tcp_port()
    k = keys.RobotKeys.for_robot("fr3")
    meta = sample_messages()["meta"]
    assert isinstance(meta, MetaMsg)
    with (
        open_session(hub_options(port, hub=True)) as robot,
        open_session(hub_options(port)) as tool,
    ):
        # keep both: dropping a token or a queryable undeclares it
        token = robot.liveliness().declare_token(k.alive)
        queryable = robot.declare_queryable(k.meta, lambda q: q.reply(k.meta, codec.encode_meta(meta)))
        found: list[str] = []
        end = time.monotonic() + TIMEOUT_S
        while not found and time.monotonic() < end:
            replies = tool.liveliness().get(keys.ALL_ALIVE, timeout=1.0)
            found = [str(r.ok.key_expr) for r in replies if r.ok is not None]
        assert found == [k.alive]
        assert keys.robot_id_from_key(found[0]) == "fr3"
        metas: list[MetaMsg] = []
        end = time.monotonic() + TIMEOUT_S
        while not metas and time.monotonic() < end:  # the queryable may not be known yet
            replies = tool.get(keys.ALL_META, timeout=1.0)
            metas = [codec.decode_meta(r.ok.payload.to_bytes()) for r in replies if r.ok is not None]
        assert [m.meta for m in metas] == [meta.meta]
        queryable.undeclare()
        token.undeclare()


def test_hub_port_in_use_gives_a_clear_error() -> None:
    port = free_tcp_port()
    with (
        open_session(hub_options(port, hub=True)),
        pytest.raises(SessionOpenError, match="--listen"),
    ):
        open_session(hub_options(port, hub=True))


CHILD = textwrap.dedent(
    """
    import sys, threading
    import numpy as np
    from rabic_contract import codec, keys
    from rabic_contract.zenoh_config import ZenohOptions, open_session

    port, dof = sys.argv[1], int(sys.argv[2])
    k = keys.RobotKeys.for_robot("fr3")
    enc = codec.CommandEncoder("ctl-child", dof)
    done = threading.Event()
    with open_session(ZenohOptions(hub_endpoint=f"tcp/127.0.0.1:{port}")) as session:
        def on_state(sample):
            msg = codec.decode_state(sample.payload.to_bytes(), dof)
            tau = -np.asarray(msg.state.q_rad)
            session.put(k.command, enc.encode(tau, state_seq=msg.seq, seq=msg.seq + 1000))
            done.set()
        sub = session.declare_subscriber(k.state, on_state)
        print("ready", flush=True)
        ok = done.wait(float(sys.argv[3]))
    sys.exit(0 if ok else 3)
    """
)


def read_line(proc: subprocess.Popen[str], timeout_s: float) -> str:
    """One line of the child's stdout, or ``""`` if none came within the timeout."""
    assert proc.stdout is not None
    with selectors.DefaultSelector() as sel:
        sel.register(proc.stdout, selectors.EVENT_READ)
        if not sel.select(timeout_s):
            return ""
    return proc.stdout.readline()


@pytest.mark.parametrize("controller_first", [True, False])
def test_two_processes_with_default_options_exchange_state_and_command(
    tmp_path: Path, controller_first: bool
) -> None:
    """The robot (hub) here, a controller in a child process: state → command.

    Either may start first: a spoke retries the hub until it appears.
    """
    port = free_tcp_port()
    script = tmp_path / "child_controller.py"
    script.write_text(CHILD)
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    k = keys.RobotKeys.for_robot("fr3")
    enc = codec.StateEncoder("fr3", DOF)
    state = sample_state()
    got: list[CommandMsg] = []
    arrived = threading.Event()

    def on_command(sample: zenoh.Sample) -> None:
        got.append(codec.decode_command(sample.payload.to_bytes(), DOF))
        arrived.set()

    def start_child() -> subprocess.Popen[str]:
        return subprocess.Popen(
            [sys.executable, str(script), str(port), str(DOF), str(3 * TIMEOUT_S)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )

    child = start_child() if controller_first else None
    try:
        if child is not None:
            assert read_line(child, TIMEOUT_S).strip() == "ready"  # its session is open
        with open_session(hub_options(port, hub=True)) as robot:
            sub = robot.declare_subscriber(k.command, on_command)
            if child is None:
                child = start_child()
                assert read_line(child, TIMEOUT_S).strip() == "ready"
            seq = 0

            def publish() -> None:
                nonlocal seq
                seq += 1
                robot.put(k.state, enc.encode(state, seq))

            assert put_until(arrived, publish, timeout_s=3 * TIMEOUT_S)
            _, err = child.communicate(timeout=TIMEOUT_S)
            assert child.returncode == 0, err
            sub.undeclare()
    finally:
        if child is not None and child.poll() is None:
            child.kill()
            child.communicate()
    cmd = got[0]
    assert cmd.controller_id == "ctl-child"
    assert 1 <= cmd.state_seq <= seq
    assert cmd.seq == cmd.state_seq + 1000
    np.testing.assert_array_equal(cmd.tau_Nm, -state.q_rad)


@pytest.mark.parametrize("name", ["robot", "controller", "operator", "recorder", "viewer", "router"])
def test_deploy_configs_keep_the_real_time_queue(name: str) -> None:
    path = Path(__file__).resolve().parents[3] / "deploy" / "zenoh" / f"{name}.json5"
    conf = zenoh.Config.from_file(path)
    assert json.loads(conf.get_json("transport/link/tx/queue/size/real_time")) == REAL_TIME_QUEUE_BATCHES
