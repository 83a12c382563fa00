"""The robots on the Zenoh network, discovered rather than configured: liveliness tokens
plus ``meta`` replies (used by the dashboard and the Foxglove bridge)."""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Callable

import zenoh

from rabic_contract.codec import decode_meta
from rabic_contract.errors import DecodeError, ParameterError
from rabic_contract.keys import ALL_ALIVE, ALL_META, robot_id_from_key
from rabic_contract.robot import RobotMeta

log = logging.getLogger("rabic.discovery")


class Discovery:
    """The robots on the Zenoh network: liveliness tokens plus ``meta`` replies.

    A liveliness subscriber (with history) tracks the running robots; a thread queries
    ``rabic/*/meta`` every ``refresh_s`` (and at once when a token appears) for the
    descriptions, so robots are discovered, not configured.
    """

    def __init__(
        self,
        session: zenoh.Session,
        on_change: Callable[[], None] | None = None,
        refresh_s: float = 2.0,
        query_timeout_s: float = 1.0,
    ) -> None:
        self.session = session
        self.on_change = on_change
        self.refresh_s = refresh_s
        self.query_timeout_s = query_timeout_s
        self._lock = threading.Lock()
        self._alive: dict[str, bool] = {}
        self._metas: dict[str, RobotMeta] = {}
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._token_sub = session.liveliness().declare_subscriber(ALL_ALIVE, self._on_token, history=True)
        self._thread = threading.Thread(target=self._run, name="discovery", daemon=True)
        self._thread.start()

    def _on_token(self, sample: zenoh.Sample) -> None:
        try:
            robot = robot_id_from_key(str(sample.key_expr))
        except ParameterError:
            return
        alive = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            was = self._alive.get(robot)
            self._alive[robot] = alive
            if alive and was is False:
                self._metas.pop(robot, None)  # restarted: its scene may have changed
        log.info("robot %r %s", robot, "is alive" if alive else "went away")
        self._wake.set()
        if self.on_change is not None:
            self.on_change()

    def _query_metas(self) -> None:
        found: dict[str, RobotMeta] = {}
        try:
            replies = self.session.get(ALL_META, timeout=self.query_timeout_s)
            for reply in replies:
                if reply.ok is None:
                    continue
                try:
                    meta = decode_meta(reply.ok.payload.to_bytes()).meta
                except DecodeError as exc:
                    log.warning("invalid meta on %s: %s", reply.ok.key_expr, exc)
                    continue
                found[meta.robot_id] = meta
        except zenoh.ZError:
            return
        changed = False
        with self._lock:
            for robot, meta in found.items():
                if self._metas.get(robot) != meta:
                    self._metas[robot] = meta
                    changed = True
        if changed and self.on_change is not None:
            self.on_change()

    def _run(self) -> None:
        while not self._stop.is_set():
            self._query_metas()
            self._wake.wait(self.refresh_s)
            self._wake.clear()

    def robots(self) -> list[str]:
        """Ids of the robots seen (alive or answering ``meta``), sorted; gone ones last."""
        with self._lock:
            ids = set(self._metas) | set(self._alive)
            return sorted(ids, key=lambda r: (self._alive.get(r) is False, r))

    def alive(self, robot_id: str) -> bool | None:
        """Liveliness of a robot: True, False (token withdrawn) or None (never seen)."""
        with self._lock:
            return self._alive.get(robot_id)

    def meta(self, robot_id: str) -> RobotMeta | None:
        """The robot's description, once it answered."""
        with self._lock:
            return self._metas.get(robot_id)

    def refresh(self) -> None:
        """Query the metas again now (asynchronously)."""
        self._wake.set()

    def close(self) -> None:
        """Stop the thread and undeclare the liveliness subscriber."""
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=2.0)
        with contextlib.suppress(zenoh.ZError):
            self._token_sub.undeclare()  # type: ignore[no-untyped-call]  # zenoh stubs leave it untyped
