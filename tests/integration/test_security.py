"""The router configuration of ``deploy/`` enforces authentication, TLS and access control.

One router (``deploy/zenoh/router.json5`` unchanged, site values on the command line)
listens on a loopback TLS endpoint; clients use ``deploy/zenoh/ROLE.json5`` (with the
passwords of ``deploy/gen-users.sh``). Proved here:

- a client without the right user/password, or without a certificate of the site's CA,
  cannot open a session (and the right identity can: the checks are not vacuous);
- the TLS endpoint does not speak plain TCP: a zenoh TCP client fails, raw bytes get a
  TLS alert and the connection closes;
- commands and control verbs from identities without the right (a viewer; an operator
  for commands; the controller's password with a viewer's certificate) never reach the
  emulator: its own ``health`` counts no rejection and no e-stop, while the same burst
  from the controller's identity is counted there, and an operator's e-stop is obeyed;
  at the router's other side, a recorder receives exactly the controller's commands and
  another viewer none; a viewer reads state, health, meta and the alive token;
- ``switch_controller`` reaches a controller-identity queryable from an operator, not
  from a viewer.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import zenoh

from rabic_contract.client import control_request
from rabic_contract.codec import CommandEncoder, decode_control, decode_health, encode_control
from rabic_contract.keys import RobotKeys
from rabic_contract.messages import VERB_CLAIM, VERB_ESTOP, VERB_SWITCH_CONTROLLER, ControlMsg, HealthMsg
from rabic_contract.robot import MODE_ESTOP
from rabic_contract.zenoh_config import SessionOpenError, open_session
from tests.integration.conftest import Collector, Proc, free_port, wait_for
from tests.integration.secure_site import Identity, SecureSite, start_rabic

pytestmark = pytest.mark.integration

KEYS = RobotKeys.for_robot("fr3")
BURST = 100
"""Commands (and as many malformed payloads) per burst."""
HEALTH_WINDOW = 5
"""Health messages (~10 Hz: ~0.5 s) to wait after a burst before reading the counters.
The controller's burst shows the counters move within this window."""


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> SecureSite:
    """Certificates and passwords of a test site."""
    return SecureSite.create(tmp_path_factory.mktemp("site"))


@pytest.fixture(scope="module")
def router(site: SecureSite, tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A router on a loopback TLS endpoint; yields the endpoint."""
    endpoint = f"tls/127.0.0.1:{free_port()}"
    proc = start_rabic("router", site.router_argv(endpoint), tmp_path_factory.mktemp("router"))
    try:
        proc.wait_output("listening on", 20.0)
        yield endpoint
    finally:
        proc.stop()


def _open(site: SecureSite, router: str, role: str, identity: Identity | None = None) -> zenoh.Session:
    return open_session(site.client_options(role, router, identity))


def test_right_identity_connects(site: SecureSite, router: str) -> None:
    """The baseline of the next test: every role's own identity opens a session."""
    for role in ("robot", "controller", "operator", "viewer", "recorder"):
        with _open(site, router, role) as session:
            assert session.info.routers_zid(), f"{role}: no router seen"


@pytest.fixture(scope="module")
def rogue_ca(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Certificates with the same role names, from another CA."""
    return SecureSite.create(tmp_path_factory.mktemp("rogue")).certs


@pytest.mark.parametrize(
    "case",
    ["wrong password", "unknown user", "another user's password", "no password", "certificate of another CA"],
)
def test_wrong_credentials_cannot_connect(site: SecureSite, router: str, rogue_ca: Path, case: str) -> None:
    identity = {
        "wrong password": Identity(password="not-the-password"),
        "unknown user": Identity(user="mallory", password="whatever"),
        "another user's password": Identity(password=site.passwords["operator"]),
        "no password": Identity(password=""),
        "certificate of another CA": Identity(cert_dir=rogue_ca),
    }[case]
    with pytest.raises(SessionOpenError), _open(site, router, "viewer", identity):
        pass


def test_no_client_certificate_cannot_connect(site: SecureSite, router: str) -> None:
    opts = site.client_options(
        "viewer",
        router,
        extra_cfg=[
            "transport/link/tls/connect_certificate:null",
            "transport/link/tls/connect_private_key:null",
        ],
    )
    with pytest.raises(SessionOpenError), open_session(opts):
        pass


def test_tls_endpoint_refuses_plain_tcp(site: SecureSite, router: str) -> None:
    port = int(router.rsplit(":", 1)[1])
    # the identity of test_right_identity_connects, over TCP to the same port
    with pytest.raises(SessionOpenError), _open(site, router.replace("tls/", "tcp/", 1), "viewer"):
        pass
    # below zenoh: a plain (zenoh-over-TCP-looking) frame is answered by a TLS alert, then EOF
    with socket.create_connection(("127.0.0.1", port), timeout=5.0) as sock:
        sock.sendall(b"\x15\x00\x01\x09" + bytes(19))
        reply = b""
        while chunk := sock.recv(4096):
            reply += chunk
    assert reply[:1] == b"\x15", f"expected a TLS alert record, got {reply.hex()}"  # content type 21
    assert reply[5:6] == b"\x02", f"expected a fatal alert, got {reply.hex()}"


class Health:
    """The emulator's health as a viewer sees it."""

    def __init__(self, session: zenoh.Session) -> None:
        self.collector = Collector(decode_health)
        self._sub = session.declare_subscriber(KEYS.health, self.collector)

    def last(self) -> HealthMsg | None:
        msg: HealthMsg | None = self.collector.last()
        return msg

    def after(self, n: int, timeout_s: float = 10.0) -> HealthMsg:
        """The health message ``n`` messages after the newest one now."""
        start = len(self.collector.snapshot())
        wait_for(lambda: len(self.collector.snapshot()) >= start + n, timeout_s, f"{n} health messages")
        msg: HealthMsg = self.collector.snapshot()[start + n - 1]
        return msg


def _burst(session: zenoh.Session, sender: str) -> None:
    """BURST commands from ``sender`` (not the lease holder) and BURST malformed payloads:
    each one that reaches the robot is counted there (``lease`` / ``malformed``)."""
    enc = CommandEncoder(sender, 7)
    with session.declare_publisher(KEYS.command, congestion_control=zenoh.CongestionControl.BLOCK) as pub:
        for i in range(BURST):
            pub.put(enc.encode(np.zeros(7), 1, i))
            pub.put(b"not msgpack\xc1")
            time.sleep(0.001)


def _estop(sender: str) -> bytes:
    return encode_control(ControlMsg(sender_id=sender, seq=1, t_send_ns=time.monotonic_ns(), verb=VERB_ESTOP))


@pytest.fixture
def emulator(site: SecureSite, router: str, tmp_path: Path) -> Iterator[Proc]:
    """An FR3 emulator (robot identity) in real time behind the router."""
    proc = start_rabic("emulator", ["emulator", *site.client_argv("robot", router)], tmp_path)
    try:
        proc.wait_output("emulator fr3", 30.0)
        yield proc
    finally:
        proc.stop()


def _holding_lease(session: zenoh.Session, holder: str) -> Callable[[], None]:
    """Keep the lease claimed for ``holder`` (so the robot checks every command it
    receives; it lapses after 1 s without a command); returns the stop function."""
    stop = threading.Event()

    def keep() -> None:
        while not stop.is_set():
            control_request(session, "fr3", holder, VERB_CLAIM, timeout_s=1.0)
            stop.wait(0.25)

    thread = threading.Thread(target=keep, name="lease-keeper", daemon=True)
    thread.start()

    def done() -> None:
        stop.set()
        thread.join(timeout=5.0)

    return done


def test_commands_and_control_only_from_their_roles(site: SecureSite, router: str, emulator: Proc) -> None:
    with (
        _open(site, router, "viewer") as viewer,
        _open(site, router, "operator") as operator,
        _open(site, router, "controller") as controller,
        _open(site, router, "controller", Identity(cert="viewer")) as stolen_password,
        _open(site, router, "recorder") as recorder,
        _open(site, router, "viewer") as onlooker,
    ):
        health = Health(viewer)
        wait_for(health.last, 20.0, "health from the emulator (a viewer reads it)")
        # the viewer also reads state, meta and the alive token
        states = Collector(bytes)
        with viewer.declare_subscriber(KEYS.state, states):
            wait_for(states.last, 10.0, "state at the viewer")
        assert any(r.ok is not None for r in viewer.get(KEYS.meta, timeout=2.0)), "viewer: no meta"
        alive = [r.ok for r in viewer.liveliness().get(KEYS.alive, timeout=2.0) if r.ok is not None]
        assert [str(s.key_expr) for s in alive] == [KEYS.alive]

        # a claim with the controller's password but a viewer's certificate gets no answer
        assert control_request(stolen_password, "fr3", "stolen", VERB_CLAIM, timeout_s=1.0) == []
        # who else sees the commands passing the router: the recorder does; a viewer does
        # not (it reads state, telemetry, health, meta and alive only). Separate sessions:
        # a session also delivers its own puts to its own subscribers, without the router.
        recorded, peeked = Collector(bytes), Collector(bytes)
        rec_sub = recorder.declare_subscriber(KEYS.command, recorded)
        peek_sub = onlooker.declare_subscriber(KEYS.command, peeked)
        release = _holding_lease(controller, "probe-holder")
        try:
            wait_for(lambda: (h := health.last()) and h.lease_holder == "probe-holder", 10.0, "the lease")
            for who, session in (("viewer", viewer), ("operator", operator), ("stolen", stolen_password)):
                _burst(session, f"intruder-{who}")
                seen = health.after(HEALTH_WINDOW)
                assert seen.rejected == {}, f"{who}'s commands reached the emulator: {seen.rejected}"
                assert seen.stale == 0 and seen.lease_holder == "probe-holder"
            # the same burst from the controller's identity reaches the robot, which rejects
            # each command by itself (not the holder): the counters above could have moved
            _burst(controller, "intruder-controller")
            seen = health.after(HEALTH_WINDOW)
            assert seen.rejected.get("lease", 0) == BURST, seen.rejected
            assert seen.rejected.get("malformed", 0) == BURST, seen.rejected
            wait_for(lambda: len(recorded.snapshot()) >= 2 * BURST, 5.0, "the commands at the recorder")
            assert len(recorded.snapshot()) == 2 * BURST, "only the controller's burst passed the router"
            assert sum(b"intruder-controller" in c for c in recorded.snapshot()) == BURST
            assert peeked.snapshot() == [], "a viewer received commands"
        finally:
            release()
            with rec_sub, peek_sub:
                pass
        assert "intruder-controller" in emulator.output()
        assert "intruder-viewer" not in emulator.output()

        # control verbs: a viewer's e-stop (query and put) is not delivered; an operator's is
        assert list(viewer.get(KEYS.control, payload=_estop("viewer"), timeout=1.0)) == []
        viewer.put(KEYS.control, _estop("viewer"))
        seen = health.after(HEALTH_WINDOW)
        assert seen.mode != MODE_ESTOP and not seen.reflex, seen
        assert "from 'viewer'" not in emulator.output()
        replies = [r.ok for r in operator.get(KEYS.control, payload=_estop("operator"), timeout=2.0) if r.ok]
        assert len(replies) == 1, "the robot answers the operator"
        wait_for(lambda: (h := health.last()) and h.mode == MODE_ESTOP, 5.0, "the operator's e-stop")


def test_switch_reaches_the_controller_only_from_operators(site: SecureSite, router: str) -> None:
    """``switch_controller`` is served by the controller: an operator's request reaches it
    through the router (query target ALL, as docs/protocol.md §6 says), a viewer's does not."""
    key = RobotKeys.for_robot("sw").control
    received: list[str] = []

    def serve(query: zenoh.Query) -> None:
        received.append(decode_control(query.payload.to_bytes() if query.payload else b"").sender_id)
        query.reply(key, b"ok")

    def ask(session: zenoh.Session, sender: str) -> list[zenoh.Sample]:
        msg = ControlMsg(
            sender_id=sender, seq=1, t_send_ns=time.monotonic_ns(), verb=VERB_SWITCH_CONTROLLER, arg="pd"
        )
        replies = session.get(
            key,
            payload=encode_control(msg),
            target=zenoh.QueryTarget.ALL,
            consolidation=zenoh.ConsolidationMode.NONE,
            timeout=2.0,
        )
        return [r.ok for r in replies if r.ok is not None]

    with (
        _open(site, router, "controller") as controller,
        _open(site, router, "operator") as operator,
        _open(site, router, "viewer") as viewer,
        controller.declare_queryable(key, serve),
    ):
        wait_for(lambda: ask(operator, "operator"), 10.0, "the operator's switch at the controller")
        assert ask(viewer, "viewer") == []
        assert "viewer" not in received and "operator" in received
