"""`rabic router`: a Zenoh router (eclipse-zenoh opens a session in router mode)."""

from __future__ import annotations

import argparse
import json
import logging
import threading

from rabic_contract.proc import run_until_signal
from rabic_contract.zenoh_config import ZenohOptions, open_session, parse_cfg_item

log = logging.getLogger("rabic.router")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `rabic router`."""
    parser.add_argument("--listen", action="append", default=[], help="endpoint (repeatable)")
    parser.add_argument("--config", help="zenoh json5 configuration (access control, TLS)")
    parser.add_argument("--cfg", action="append", default=[], help="KEY:VALUE (repeatable)")
    parser.add_argument("--verbose", action="store_true")


def run(ns: argparse.Namespace) -> int:
    """Entry point of `rabic router`."""
    return serve(ns.listen, ns.config, ns.cfg)


def serve(listen: list[str], config: str | None, cfg: list[str]) -> int:
    """Run a router until a signal. Without ``--config``: listens on ``listen`` (default
    tcp/0.0.0.0:7447), no multicast scouting."""
    items = tuple(parse_cfg_item(c) for c in cfg)
    if config:
        opts = ZenohOptions(mode="router", config_file=config, listen=tuple(listen), cfg=items)
    else:
        opts = ZenohOptions(
            mode="router",
            listen=tuple(listen) or ("tcp/0.0.0.0:7447",),
            cfg=(*items, ("connect/endpoints", json.dumps([]))),
        )
    stop = threading.Event()
    with open_session(opts) as session:
        log.info("zenoh router %s listening on %s", session.zid(), ", ".join(listen) or "(config)")
        run_until_signal(lambda: stop.wait(), stop.set, name="router")
    return 0
