# mypy: disallow-untyped-calls=False
"""A disturbing network between a robot and its controller: a Zenoh relay.

    python -m tests.integration.netrelay --robot fr3 --robot-hub A --controller-hub B \\
        --report FILE [--seed N] [--start-after N] [--window N] [--every N] [--delay-ms X]

Two Zenoh islands that do not meet: the robot listens on hub A, the controller on hub B
(this process listens there). The relay subscribes on one side and re-publishes on the
other: ``state`` A → B, ``command`` B → A, and answers ``meta`` / ``control`` queries on B by
querying A. Every message is forwarded at once, except at planned **events**: from the
``start-after``-th state the robot sent in ``move`` mode on, for ``window`` states, every
``every``-th state seq (± a random offset) gets one disturbance, the kinds taken in turn:

=================  =====================================================================
``drop_state``     state s is not forwarded (the controller never sees it)
``reorder_state``  state s is held and forwarded right after state s+1
``drop_cmd``       the command answering s is not forwarded
``delay_cmd``      the command answering s is forwarded ``delay-ms`` late (past its deadline)
``dup_cmd``        the command answering s is forwarded twice
``reorder_cmd``    the command answering s is held and forwarded right after that of s+1
=================  =====================================================================

Windows repeat, ``gap`` states apart (a test may need a second one, e.g. when the loaded
machine tripped a reflex in the first). The relay's own publishers use congestion control
BLOCK: it never drops anything it did not plan to. Whenever a window has passed it writes
a JSON report (windows, events, what was done) to ``--report`` (atomically), and again on
exit (SIGTERM).
"""

from __future__ import annotations

import argparse
import heapq
import json
import os
import queue
import random
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import msgpack
import zenoh

from rabic_contract.keys import RobotKeys
from rabic_contract.rt import make_process_realtime
from rabic_contract.zenoh_config import ZenohOptions, open_session, parse_cfg_item

KINDS = ("drop_state", "reorder_state", "drop_cmd", "delay_cmd", "dup_cmd", "reorder_cmd")


class Timer:
    """Runs callables at given monotonic times on one thread."""

    def __init__(self) -> None:
        self._heap: list[tuple[int, int, Callable[[], None]]] = []
        self._cv = threading.Condition()
        self._n = 0
        self._stop = False
        self._thread = threading.Thread(target=self._run, name="relay-timer", daemon=True)
        self._thread.start()

    def at(self, t_ns: int, fn: Callable[[], None]) -> None:
        with self._cv:
            self._n += 1
            heapq.heappush(self._heap, (t_ns, self._n, fn))
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._stop and (not self._heap or self._heap[0][0] > time.monotonic_ns()):
                    timeout = None if not self._heap else (self._heap[0][0] - time.monotonic_ns()) * 1e-9
                    self._cv.wait(timeout)
                if self._stop:
                    return
                _, _, fn = heapq.heappop(self._heap)
            fn()

    def close(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._thread.join(timeout=2.0)


class Relay:
    """Forwards one robot's traffic between two sessions, with planned disturbances."""

    def __init__(
        self,
        robot_side: zenoh.Session,
        controller_side: zenoh.Session,
        robot_id: str,
        *,
        seed: int,
        start_after: int,
        window: int,
        every: int,
        gap: int,
        delay_ms: float,
        report: Path,
    ) -> None:
        self.a, self.b = robot_side, controller_side
        self.keys = RobotKeys.for_robot(robot_id)
        self.rng = random.Random(seed)
        self.start_after, self.window, self.every, self.gap = start_after, window, every, gap
        self.delay_ns = int(delay_ms * 1e6)
        self.report_path = report
        self.timer = Timer()
        self.lock = threading.Lock()
        self.events: dict[int, str] = {}  # state seq -> kind
        self.done: dict[str, list[int]] = {k: [] for k in KINDS}
        self.windows: list[tuple[int, int]] = []  # [first, end) state seqs
        self.moving = 0
        self.forwarded = {"state": 0, "command": 0}
        self.reported = 0  # windows reported
        self._held_state: tuple[int, bytes] | None = None
        self._held_cmd: tuple[int, bytes] | None = None
        block, rt = zenoh.CongestionControl.BLOCK, zenoh.Priority.REAL_TIME
        k = self.keys
        self.state_pub = self.b.declare_publisher(
            k.state, express=True, congestion_control=block, priority=rt
        )
        self.cmd_pub = self.a.declare_publisher(
            k.command, express=True, congestion_control=block, priority=rt
        )
        self.queries: queue.SimpleQueue[zenoh.Query | None] = queue.SimpleQueue()
        cb = zenoh.handlers.Callback
        self.subs = [
            self.a.declare_subscriber(k.state, cb(self._on_state, indirect=False)),
            self.b.declare_subscriber(k.command, cb(self._on_command, indirect=False)),
        ]
        self.queryables = [
            self.b.declare_queryable(k.meta, self.queries.put),
            self.b.declare_queryable(k.control, self.queries.put),
        ]
        self.query_thread = threading.Thread(target=self._serve_queries, name="relay-queries", daemon=True)
        self.query_thread.start()

    # ------------------------------------------------------------ planning

    def _plan(self, w0: int) -> None:
        """Pick the disturbed seqs of a window starting at ``w0``, the kinds in turn."""
        self.windows.append((w0, w0 + self.window))
        n = 0
        seq = w0 + self.every
        while seq < w0 + self.window - self.every:
            s = seq + self.rng.randint(-self.every // 4, self.every // 4)
            self.events[s] = KINDS[n % len(KINDS)]
            n += 1
            seq += self.every

    # ------------------------------------------------------------ state path A -> B

    def _send_state(self, payload: bytes) -> None:
        self.state_pub.put(payload)
        self.forwarded["state"] += 1

    def _on_state(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        m = msgpack.unpackb(payload)
        seq = int(m["seq"])
        with self.lock:
            if not self.windows:
                if m.get("mode") == "move":
                    self.moving += 1
                    if self.moving >= self.start_after:
                        self._plan(seq + 1)
            elif seq == self.windows[-1][1] + self.gap:
                self._plan(seq)
            kind = self.events.get(seq)
            held, self._held_state = self._held_state, None
            if kind == "drop_state":
                self.done[kind].append(seq)
            elif kind == "reorder_state":
                self._held_state = (seq, payload)
            else:
                self._send_state(payload)
            if held is not None:  # the state held back goes out after its successor
                self._send_state(held[1])
                self.done["reorder_state"].append(held[0])
            self._maybe_report(seq)

    # ------------------------------------------------------------ command path B -> A

    def _send_cmd(self, payload: bytes) -> None:
        self.cmd_pub.put(payload)
        self.forwarded["command"] += 1

    def _release_cmd(self, state_seq: int) -> None:
        with self.lock:
            held = self._held_cmd
            if held is not None and held[0] == state_seq:
                self._held_cmd = None
                self._send_cmd(held[1])
                self.done["reorder_cmd"].append(held[0])

    def _on_command(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        try:
            s = int(msgpack.unpackb(payload)["state_seq"])
        except Exception:
            s = -1
        with self.lock:
            kind = self.events.get(s)
            held, self._held_cmd = self._held_cmd, None
            if kind in ("drop_cmd", "delay_cmd", "dup_cmd", "reorder_cmd") and s in self.done[kind]:
                kind = None  # the event applies to the first command for s only
            if kind == "drop_cmd":
                self.done[kind].append(s)
            elif kind == "delay_cmd":
                self.done[kind].append(s)
                self.timer.at(time.monotonic_ns() + self.delay_ns, lambda: self._delayed(payload))
            elif kind == "dup_cmd":
                self._send_cmd(payload)
                self._send_cmd(payload)
                self.done[kind].append(s)
            elif kind == "reorder_cmd":
                self._held_cmd = (s, payload)
                # if no successor comes (its state was dropped), release it anyway
                self.timer.at(time.monotonic_ns() + 20 * self.delay_ns, lambda: self._release_cmd(s))
            else:
                self._send_cmd(payload)
            if held is not None:
                self._send_cmd(held[1])
                self.done["reorder_cmd"].append(held[0])

    def _delayed(self, payload: bytes) -> None:
        with self.lock:
            self._send_cmd(payload)

    # ------------------------------------------------------------ queries B -> A

    def _serve_queries(self) -> None:
        while True:
            q = self.queries.get()
            if q is None:
                return
            payload = q.payload.to_bytes() if q.payload is not None else None
            try:
                replies = self.a.get(
                    str(q.key_expr),
                    payload=payload,
                    timeout=2.0,
                    target=zenoh.QueryTarget.ALL,
                    consolidation=zenoh.ConsolidationMode.NONE,
                )
                for r in replies:
                    if r.ok is not None:
                        q.reply(r.ok.key_expr, r.ok.payload.to_bytes())
            except zenoh.ZError:
                pass
            finally:
                q.drop()

    # ------------------------------------------------------------ report

    def report(self) -> dict[str, Any]:
        with self.lock:
            return {
                "windows": [list(w) for w in self.windows],
                "events": {str(s): k for s, k in sorted(self.events.items())},
                "done": {k: sorted(v) for k, v in self.done.items()},
                "forwarded": dict(self.forwarded),
            }

    def _maybe_report(self, seq: int) -> None:
        w = self.windows
        if len(w) > self.reported and seq >= w[self.reported][1] + 50:
            self.reported += 1
            threading.Thread(target=self.write_report, daemon=True).start()

    def write_report(self) -> None:
        tmp = self.report_path.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.report()))
        os.replace(tmp, self.report_path)

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()
        for qa in self.queryables:
            qa.undeclare()
        self.queries.put(None)
        self.query_thread.join(timeout=3.0)
        self.timer.close()
        self.state_pub.undeclare()
        self.cmd_pub.undeclare()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point (see the module docstring)."""
    p = argparse.ArgumentParser(prog="netrelay")
    p.add_argument("--robot", default="fr3")
    p.add_argument("--robot-hub", required=True, help="the robot's hub endpoint (connect)")
    p.add_argument("--controller-hub", required=True, help="the hub the controller connects to (listen)")
    p.add_argument("--report", required=True)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--start-after", type=int, default=1500, help="states in move mode before the window")
    p.add_argument("--window", type=int, default=3000, help="states in the window")
    p.add_argument("--every", type=int, default=25, help="one event every this many states")
    p.add_argument("--gap", type=int, default=500, help="states between two windows")
    p.add_argument("--delay-ms", type=float, default=5.0)
    p.add_argument("--rt", action="store_true", help="SCHED_FIFO for the relay's threads")
    p.add_argument("--cfg", action="append", default=[], help="zenoh KEY:VALUE for both sessions")
    ns = p.parse_args(argv)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda signum, frame: done.set())
    signal.signal(signal.SIGINT, lambda signum, frame: done.set())
    sys.setswitchinterval(1e-4)
    cfg = tuple(parse_cfg_item(c) for c in ns.cfg)
    with (
        open_session(ZenohOptions(hub_endpoint=ns.robot_hub, cfg=cfg)) as a,
        open_session(ZenohOptions(hub=True, hub_endpoint=ns.controller_hub, cfg=cfg)) as b,
    ):
        relay = Relay(
            a,
            b,
            ns.robot,
            seed=ns.seed,
            start_after=ns.start_after,
            window=ns.window,
            every=ns.every,
            gap=ns.gap,
            delay_ms=ns.delay_ms,
            report=Path(ns.report),
        )
        if ns.rt:
            make_process_realtime()
        print("relay ready", flush=True)
        done.wait()
        relay.close()
        relay.write_report()
    return 0


if __name__ == "__main__":
    sys.exit(main())
