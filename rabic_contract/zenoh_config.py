"""Zenoh configuration from command-line options, as zenoh's own tools take them.

Options: ``--mode peer|client|router``, ``--connect ENDPOINT`` and ``--listen ENDPOINT``
(repeatable), ``--config FILE`` (json5), ``--cfg KEY:VALUE`` (repeatable; VALUE is json5),
plus ``--hub ENDPOINT``, the local rendezvous point.

Defaults (no ``--config``): peer mode, loopback only, multicast scouting off. With
multicast off, processes find each other through a *hub* endpoint on loopback
(:data:`DEFAULT_HUB_ENDPOINT`): the robot process (``hub=True``) listens on it; every
other process listens on a free loopback port and connects to it. Zenoh's gossip
(on) then tells the processes about each other and they connect directly, so the robot,
the controller, the dashboard and the CLI form a full mesh with no router. A process
connecting before the hub exists keeps retrying (every 0.1 s, backing off to 1 s).

A second robot on the same machine takes ``--listen tcp/127.0.0.1:PORT``: it then also
connects to the hub, and gossip makes it visible to everyone.

With ``--config FILE`` the file replaces these defaults (like zenoh's tools); only the
options given explicitly are applied on top of it, ``--cfg`` last.
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import zenoh

from rabic_contract.errors import ParameterError, RabicError

ZENOH_MODES = ("peer", "client", "router")
DEFAULT_HUB_PORT = 7448
"""Default hub port: next to zenohd's 7447, so a local router can run alongside."""
DEFAULT_HUB_ENDPOINT = f"tcp/127.0.0.1:{DEFAULT_HUB_PORT}"
LOOPBACK_ANY_PORT = "tcp/127.0.0.1:0"
"""A listening endpoint on a free loopback port (chosen by the OS)."""
CONNECT_RETRY = {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}
"""Reconnection back-off to the hub (zenoh's default ends at 4 s; a robot restart should
be seen within ~1 s)."""
REAL_TIME_QUEUE_BATCHES = 16
"""Transmission queue of the ``REAL_TIME`` priority per link, in batches (zenoh's default:
2). ``state`` and ``command`` are express (one message per batch) with congestion control
``DROP``: when the sending process's zenoh thread is not scheduled for ~2 ms (a loaded
machine), a queue of 2 fills and every further put first blocks for up to 1 ms
(``wait_before_drop``) and is then dropped, for every subscriber at once. 16 batches
ride out such a stall without blocking the robot loop or losing a sample (measured: ~40 to
330 of 15 000 states lost per subscriber in 15 s under load with 2, 0 to 1 with 16)."""


class SessionOpenError(RabicError, ConnectionError):
    """Zenoh refused to open a session (e.g. the listening port is taken)."""


@dataclass(frozen=True, slots=True)
class ZenohOptions:
    """How to open a Zenoh session.

    Attributes:
        mode: ``"peer"``, ``"client"`` or ``"router"``; ``None``: peer, or the file's mode.
        connect: endpoints to connect to (e.g. ``"tcp/127.0.0.1:7448"``); empty: the hub
            (unless this process listens on the hub).
        listen: endpoints to listen on; empty: the hub if ``hub`` else a free loopback port.
        config_file: a zenoh json5 configuration file replacing the defaults.
        cfg: ``(key, json5 value)`` pairs inserted last (``--cfg KEY:VALUE``).
        hub: this process is the rendezvous point (the robot).
        hub_endpoint: the rendezvous endpoint.
    """

    mode: str | None = None
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: str | None = None
    cfg: tuple[tuple[str, str], ...] = ()
    hub: bool = False
    hub_endpoint: str = DEFAULT_HUB_ENDPOINT

    def __post_init__(self) -> None:
        if self.mode is not None and self.mode not in ZENOH_MODES:
            raise ParameterError("mode", f"got {self.mode!r}", f"one of {', '.join(ZENOH_MODES)}")
        for name in ("connect", "listen"):
            for endpoint in getattr(self, name):
                _check_endpoint(name, endpoint)
        _check_endpoint("hub_endpoint", self.hub_endpoint)
        for key, value in self.cfg:
            if not key or not value:
                raise ParameterError("cfg", f"got ({key!r}, {value!r})", "KEY:VALUE, both non-empty")

    @property
    def effective_mode(self) -> str:
        """The mode used without a config file."""
        return self.mode or "peer"

    def default_listen(self) -> tuple[str, ...]:
        """Listening endpoints without a config file (none for a client)."""
        if self.effective_mode == "client":
            return ()
        if self.listen:
            return self.listen
        return (self.hub_endpoint,) if self.hub else (LOOPBACK_ANY_PORT,)

    def default_connect(self) -> tuple[str, ...]:
        """Connect endpoints without a config file."""
        if self.connect:
            return self.connect
        return () if self.hub_endpoint in self.default_listen() else (self.hub_endpoint,)


def _check_endpoint(name: str, endpoint: str) -> None:
    proto, sep, address = endpoint.partition("/") if isinstance(endpoint, str) else ("", "", "")
    if not (sep and proto and address):
        raise ParameterError(name, f"got {endpoint!r}", "an endpoint like 'tcp/127.0.0.1:7448'")


def parse_cfg_item(text: str) -> tuple[str, str]:
    """Split ``KEY:VALUE`` at the first colon (VALUE may hold colons, e.g. endpoints).

    Raises:
        ParameterError: no colon, or an empty key or value.
    """
    key, sep, value = text.partition(":")
    key, value = key.strip(), value.strip()
    if not sep or not key or not value:
        raise ParameterError(
            "cfg", f"got {text!r}", "KEY:VALUE with a json5 VALUE, e.g. 'scouting/delay:100'"
        )
    return key, value


def _cfg_argument(text: str) -> tuple[str, str]:
    try:
        return parse_cfg_item(text)
    except ParameterError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_zenoh_arguments(parser: argparse.ArgumentParser, *, hub: bool = False) -> None:
    """Add the zenoh options to ``parser`` (in their own group; dests start with ``zenoh_``).

    Args:
        parser: the parser to extend.
        hub: this program is the rendezvous point (the robot emulator).
    """
    group = parser.add_argument_group("zenoh")
    listen_default = "the hub" if hub else LOOPBACK_ANY_PORT
    group.add_argument("--mode", dest="zenoh_mode", choices=ZENOH_MODES, help="session mode (default: peer)")
    group.add_argument(
        "--connect",
        dest="zenoh_connect",
        metavar="ENDPOINT",
        action="append",
        default=[],
        help="endpoint to connect to, repeatable (default: the hub)",
    )
    group.add_argument(
        "--listen",
        dest="zenoh_listen",
        metavar="ENDPOINT",
        action="append",
        default=[],
        help=f"endpoint to listen on, repeatable (default: {listen_default})",
    )
    group.add_argument("--config", dest="zenoh_config", metavar="FILE", help="zenoh json5 configuration file")
    group.add_argument(
        "--cfg",
        dest="zenoh_cfg",
        metavar="KEY:VALUE",
        action="append",
        default=[],
        type=_cfg_argument,
        help="set a configuration key to a json5 value, repeatable (e.g. 'scouting/delay:100')",
    )
    group.add_argument(
        "--hub",
        dest="zenoh_hub_endpoint",
        metavar="ENDPOINT",
        default=DEFAULT_HUB_ENDPOINT,
        help=f"local rendezvous endpoint (default: {DEFAULT_HUB_ENDPOINT})",
    )
    parser.set_defaults(zenoh_is_hub=hub)


def zenoh_argv(ns: argparse.Namespace, *, shared_only: bool = False) -> list[str]:
    """The zenoh options parsed by :func:`add_zenoh_arguments`, as arguments again (for the
    child processes of `rabic up`, a lock-step run or a benchmark).

    Args:
        ns: the parsed arguments.
        shared_only: only ``--config``, ``--connect`` and ``--cfg`` (for children that meet
            at a private hub of their own).
    """
    argv: list[str] = []
    if ns.zenoh_mode and not shared_only:
        argv += ["--mode", ns.zenoh_mode]
    for e in ns.zenoh_connect:
        argv += ["--connect", e]
    if not shared_only:
        for e in ns.zenoh_listen:
            argv += ["--listen", e]
    if ns.zenoh_config:
        argv += ["--config", ns.zenoh_config]
    for k, v in ns.zenoh_cfg:
        argv += ["--cfg", f"{k}:{v}"]
    if not shared_only and ns.zenoh_hub_endpoint != DEFAULT_HUB_ENDPOINT:
        argv += ["--hub", ns.zenoh_hub_endpoint]
    return argv


def options_from_args(ns: argparse.Namespace) -> ZenohOptions:
    """Build :class:`ZenohOptions` from arguments parsed after :func:`add_zenoh_arguments`.

    Raises:
        ParameterError: an option value is invalid.
    """
    return ZenohOptions(
        mode=ns.zenoh_mode,
        connect=tuple(ns.zenoh_connect),
        listen=tuple(ns.zenoh_listen),
        config_file=ns.zenoh_config,
        cfg=tuple(ns.zenoh_cfg),
        hub=bool(ns.zenoh_is_hub),
        hub_endpoint=ns.zenoh_hub_endpoint,
    )


def _insert(conf: zenoh.Config, key: str, value_json5: str) -> None:
    try:
        conf.insert_json5(key, value_json5)
    except zenoh.ZError as exc:
        raise ParameterError(
            key, f"zenoh refused {value_json5!r}: {exc}", "a zenoh config key and a json5 value"
        ) from None


def make_config(opts: ZenohOptions) -> zenoh.Config:
    """Build the zenoh configuration.

    Raises:
        ParameterError: the file cannot be read, or zenoh rejects a key or value.
    """
    if opts.config_file is not None:
        path = Path(opts.config_file)
        try:
            conf = zenoh.Config.from_file(path)
        except (zenoh.ZError, OSError) as exc:
            raise ParameterError("config", f"cannot load {path}: {exc}", "a zenoh json5 file") from None
        if opts.mode is not None:
            _insert(conf, "mode", json.dumps(opts.mode))
        if opts.connect:
            _insert(conf, "connect/endpoints", json.dumps(list(opts.connect)))
        if opts.listen:
            _insert(conf, "listen/endpoints", json.dumps(list(opts.listen)))
    else:
        conf = zenoh.Config()
        _insert(conf, "mode", json.dumps(opts.effective_mode))
        _insert(conf, "scouting/multicast/enabled", "false")
        _insert(conf, "scouting/gossip/enabled", "true")
        _insert(conf, "connect/endpoints", json.dumps(list(opts.default_connect())))
        _insert(conf, "connect/retry", json.dumps(CONNECT_RETRY))
        _insert(conf, "transport/link/tx/queue/size/real_time", str(REAL_TIME_QUEUE_BATCHES))
        if opts.effective_mode != "client":
            _insert(conf, "listen/endpoints", json.dumps(list(opts.default_listen())))
    for key, value in opts.cfg:
        _insert(conf, key, value)
    return conf


def open_session(opts: ZenohOptions) -> zenoh.Session:
    """Open a session; use it as a context manager (``with open_session(o) as s:``) or close it.

    Raises:
        ParameterError: invalid configuration.
        SessionOpenError: zenoh could not open the session (the message suggests a fix).
    """
    conf = make_config(opts)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        hint = ""
        if "Address already in use" in str(exc):
            hint = (
                " - another process (a robot?) already listens there; pass --listen "
                "tcp/127.0.0.1:PORT for a second robot, or --hub for another rendezvous"
            )
        raise SessionOpenError(f"cannot open a zenoh session: {exc}{hint}") from None


def publisher_matched(pub: zenoh.Publisher) -> bool:
    """Whether a subscriber anywhere on the network matches ``pub``'s key."""
    status: object = pub.matching_status  # a MatchingStatus at run time (the stub says bool)
    return bool(getattr(status, "matching", status))


def wait_matched(pub: zenoh.Publisher, timeout_s: float, give_up: Callable[[], bool] | None = None) -> bool:
    """Wait until a subscriber matches ``pub`` (woken by a matching listener), at most
    ``timeout_s`` [s], or until ``give_up()`` (checked every 50 ms) says so; returns whether
    one matches."""
    matched = threading.Event()
    listener = pub.declare_matching_listener(lambda st: matched.set() if st.matching else None)
    try:
        deadline = time.monotonic() + timeout_s
        while not (matched.is_set() or publisher_matched(pub)):
            if (give_up is not None and give_up()) or time.monotonic() > deadline:
                return False
            matched.wait(min(0.05, max(0.0, deadline - time.monotonic())))
        return True
    finally:
        listener.undeclare()  # type: ignore[no-untyped-call]  # zenoh stubs leave it untyped
