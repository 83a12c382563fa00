"""What happened in a recording, state by state: `rabic inspect`.

A recording of `rabic record` holds every state the robot sent and every command the
controller sent, each with its sender's send time. This module pairs them the way the
robot does (a command answers the state whose ``seq`` it carries in ``state_seq``) and says,
for every state, when it was answered: in time (its command was sent within the robot's
deadline after the state), late, or never (the controller skipped or lost it). Those two
are the misses the robot counted; runs of them are what trips the communication reflex.

**Pair after reading, never in file order.** The recorder's subscriptions deliver
independently: in a loaded half hour its state subscription ran 1–6 ms behind its
command subscription, so a command is often written before the state it answers. Every
state and command in the span is collected first, then paired by ``seq``.

**Times.** A state's time is its send time (``t_send_ns``, the robot's
``CLOCK_MONOTONIC``) minus the recording's first arrival (the recorder's), in seconds: on
one host the clocks are the same, so the recorder's lag does not move a state. An answer
time is the command's send time minus its state's (controller and robot clocks): exact on
one host, meaningless across hosts with unsynchronised clocks (:attr:`Timeline.clock_warning`).
The robot's own deadline also covers the transport back (``deadline = period − margin``
after the state, measured at the robot); an answer sent inside the deadline can still
arrive after it, so the robot's count (its health messages, shown next to ours) is the
reference, ours the explanation.

**Robot restarts.** A robot's ``seq`` starts again when its process does; a drop of
``seq`` in send order starts a new epoch and commands pair within theirs.
"""

from __future__ import annotations

import contextlib
from array import array
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rabic_contract import codec
from rabic_contract.errors import DecodeError, ParameterError
from rabic_contract.messages import CONSECUTIVE_MISS_LIMIT, SUCCESS_RATE_WINDOW, HealthMsg
from rabic_contract.robot import MODE_MOVE, MODES
from rabic_recorder.recorder import RAW_ENCODING, ReadResult, RecordingError, _command_dof, read_recording

DEFAULT_MARGIN_NS = 100_000
"""The paced robot loop's margin (``robot_runtime.loop.LoopConfig.margin_ns``): its
deadline for a state's command is ``period − margin`` after sending the state."""
PAIRING_MARGIN_NS = 200_000_000
"""A window is read this much wider on each side, so that the commands of its first and
last states (and the states of its first commands) are in it: 200 periods is more than
any answer that still counts, and than the recorder's lag between its subscriptions."""
IN_TIME, LATE, UNANSWERED, NOT_AWAITED = "in time", "late", "unanswered", "not awaited"
"""A state's :attr:`Timeline.status` (0–3); a robot awaits an answer only in ``move`` mode
(idle with nobody holding its lease, in a reflex or an e-stop it counts no misses)."""

_KINDS = ("state", "command", "health", "meta")
_MOVE = MODES.index(MODE_MOVE)
_ROBOT_VERDICT = {1: "hit", 0: "missed", -1: None}
"""A state's :attr:`Timeline.robot_outcome` as :func:`window` gives it."""
_STATE_ARRAYS = (
    "state_seq",
    "state_tick",
    "state_t_send_ns",
    "state_time_s",
    "state_success_rate",
    "state_reflex",
    "state_mode",
)
"""The per-state arrays of :class:`Timeline`, sorted together."""


@dataclass
class Timeline:
    """The states, commands and health messages of a recording (or a span of it), paired.

    State arrays are in send order (shape (n_states,)); command arrays in send order
    (shape (n_commands,)).

    Attributes:
        path: the recording.
        complete: the file ended with its footer.
        error: why reading stopped early, ``""`` if it did not.
        start_ns: the recording's first arrival (recorder clock) [ns]: time 0.
        robot_id, model, dof, period_ns: from the robot's ``meta`` (defaults when absent).
        deadline_ns: a command sent later than this after its state is late [ns].
        state_seq, state_tick, state_t_send_ns, state_time_s, state_success_rate,
            state_reflex: per state, as sent.
        state_mode: per state, its mode's index in :data:`rabic_contract.robot.MODES`.
        state_epoch: which run of the robot (0, 1, … at each restart).
        answered: whether any command answered the state.
        answer_ns: the first answering command's send time minus the state's [ns] (0 where
            none did; negative only when the senders' clocks differ).
        answers: how many commands answered the state.
        cmd_seq, cmd_state_seq, cmd_t_send_ns: per command.
        controllers: the controller ids seen, in order of appearance.
        health: ``(send time [s], message)`` in send order.
        rejected: payloads the contract's decoders reject, per kind (not paired).
        robot_outcome: per state, what the robot itself made of it, read from its success
            rate (:func:`robot_outcomes`): 1 its command arrived in time, 0 the robot missed
            it, -1 not known (not awaited, or the rate's window not known there).
    """

    path: Path
    complete: bool
    error: str
    start_ns: int
    robot_id: str
    model: str
    dof: int
    period_ns: int
    deadline_ns: int
    state_seq: np.ndarray
    state_tick: np.ndarray
    state_t_send_ns: np.ndarray
    state_time_s: np.ndarray
    state_success_rate: np.ndarray
    state_reflex: np.ndarray
    state_mode: np.ndarray
    state_epoch: np.ndarray
    answered: np.ndarray
    answer_ns: np.ndarray
    answers: np.ndarray
    cmd_seq: np.ndarray
    cmd_state_seq: np.ndarray
    cmd_t_send_ns: np.ndarray
    controllers: list[str]
    health: list[tuple[float, HealthMsg]]
    rejected: dict[str, int] = field(default_factory=dict)
    robot_outcome: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8))

    @property
    def n_states(self) -> int:
        """States in the timeline."""
        return int(self.state_seq.shape[0])

    @property
    def t_s(self) -> np.ndarray:
        """Each state's time since the recording's start [s], shape (n_states,)."""
        return (self.state_t_send_ns - self.start_ns) * 1e-9

    @property
    def status(self) -> np.ndarray:
        """Per state: 0 in time, 1 late, 2 unanswered, 3 not awaited (shape (n_states,),
        int8; :data:`IN_TIME` …)."""
        out = np.full(self.n_states, 2, np.int8)
        out[self.answered] = 0
        out[self.answered & (self.answer_ns > self.deadline_ns)] = 1
        out[self.state_mode != _MOVE] = 3
        return out

    @property
    def clock_warning(self) -> str:
        """Why answer times cannot be trusted (``""`` when they can): commands sent before
        the state they answer, i.e. the senders' clocks differ (other hosts)."""
        early = int(np.count_nonzero(self.answered & (self.answer_ns < 0)))
        if early == 0:
            return ""
        return (
            f"{early} commands were sent before the state they answer: the robot's and the "
            "controller's clocks differ (other hosts?), so answer times are not comparable"
        )


# ---------------------------------------------------------------- reading


def _raw_messages(
    path: Path, res: ReadResult, span_ns: tuple[int, int] | None
) -> Iterator[tuple[str, int, bytes]]:
    """``(kind, log time, payload)`` of the raw state, command, health and meta messages;
    with ``span_ns`` (log times, relative to the first message) only those in it (and every
    meta). An indexed (complete) file is read through its chunk index, so a span of a 2 GB
    recording takes a second; a truncated one is read from the start."""
    from mcap.reader import make_reader

    summary = None
    with open(path, "rb") as fh:
        with contextlib.suppress(Exception):  # no summary: a truncated file, read as a stream
            summary = make_reader(fh).get_summary()
        if summary is not None and summary.statistics is not None and summary.chunk_indexes:
            res.complete = True
            start = summary.statistics.message_start_time
            yield "start", start, b""
            topics = {
                ch.topic: ch.metadata["key"].rsplit("/", 1)[-1]
                for ch in summary.channels.values()
                if ch.message_encoding == RAW_ENCODING and "key" in ch.metadata
            }
            wanted = {t: k for t, k in topics.items() if k in _KINDS}
            reader = make_reader(fh)
            meta = [t for t, k in wanted.items() if k == "meta"]
            for _, _ch, m in reader.iter_messages(topics=meta):
                yield "meta", m.log_time, m.data
            streams = [t for t, k in wanted.items() if k != "meta"]
            lo, hi = (None, None) if span_ns is None else (start + span_ns[0], start + span_ns[1])
            for _, ch, m in reader.iter_messages(topics=streams, starting_at=lo, ending_before=hi):
                yield wanted[ch.topic], m.log_time, m.data
            return
    first: int | None = None
    for msg in read_recording(path, res, raw=True):
        if first is None:
            first = msg.log_time_ns
            yield "start", first, b""
        if msg.kind not in _KINDS:
            continue
        rel = msg.log_time_ns - first
        if msg.kind == "meta" or span_ns is None or span_ns[0] <= rel < span_ns[1]:
            yield msg.kind, msg.log_time_ns, msg.data


def load(
    path: str | Path,
    *,
    span_s: tuple[float, float] | None = None,
    deadline_us: float | None = None,
) -> Timeline:
    """Read a recording (or the span ``[a, b)`` seconds of it, widened by
    :data:`PAIRING_MARGIN_NS` for the pairing) and pair its states and commands.

    Args:
        path: a `rabic record` MCAP file.
        span_s: only this span [s from the recording's start]; None: all of it.
        deadline_us: a command sent later than this after its state is late [µs];
            None: the robot's (``period − 100 µs``, :data:`DEFAULT_MARGIN_NS`).

    Raises:
        RecordingError: not a recording.
        ParameterError: an empty or reversed span, a deadline ≤ 0.
    """
    path = Path(path)
    if span_s is not None and not span_s[0] < span_s[1]:
        raise ParameterError("span", f"is {span_s}", "a start before its end [s]")
    if deadline_us is not None and not deadline_us > 0:
        raise ParameterError("deadline_us", f"is {deadline_us}", "> 0 µs")
    span_ns = None
    if span_s is not None:
        span_ns = (int(span_s[0] * 1e9) - PAIRING_MARGIN_NS, int(span_s[1] * 1e9) + PAIRING_MARGIN_NS)
    res = ReadResult()
    start_ns = 0
    robot_id, model, dof, period_ns = "", "", 0, 1_000_000
    s_seq, s_tick, s_t = array("q"), array("q"), array("q")
    s_time, s_sr = array("d"), array("d")
    s_reflex, s_mode = array("b"), array("b")
    c_seq, c_state, c_t = array("q"), array("q"), array("q")
    controllers: dict[str, int] = {}
    health: list[tuple[int, HealthMsg]] = []
    rejected: dict[str, int] = {}
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    for kind, log_ns, data in _raw_messages(path, res, span_ns):
        try:
            if kind == "state":
                s = codec.decode_state(data, dof or None)
                st = s.state
                dof = st.dof
                s_seq.append(s.seq)
                s_tick.append(st.tick)
                s_t.append(s.t_send_ns)
                s_time.append(st.time_s)
                s_sr.append(st.success_rate)
                s_reflex.append(st.reflex)
                s_mode.append(MODES.index(st.mode))
                robot_id = robot_id or s.robot_id
            elif kind == "command":
                c = codec.decode_command(data, dof or _command_dof(data))
                c_seq.append(c.seq)
                c_state.append(c.state_seq)
                c_t.append(c.t_send_ns)
                controllers.setdefault(c.controller_id, len(controllers))
            elif kind == "health":
                h = codec.decode_health(data)
                health.append((h.t_send_ns, h))
            elif kind == "meta":
                m = codec.decode_meta(data).meta
                robot_id, model, dof, period_ns = m.robot_id, m.model, m.dof, m.period_ns
            else:  # "start"
                start_ns = log_ns
        except DecodeError:
            rejected[kind] = rejected.get(kind, 0) + 1
    deadline_ns = period_ns - DEFAULT_MARGIN_NS if deadline_us is None else int(deadline_us * 1e3)
    return _pair(
        Timeline(
            path=path,
            complete=res.complete,
            error=res.error,
            start_ns=start_ns,
            robot_id=robot_id,
            model=model,
            dof=dof,
            period_ns=period_ns,
            deadline_ns=deadline_ns,
            state_seq=np.frombuffer(s_seq, np.int64),
            state_tick=np.frombuffer(s_tick, np.int64),
            state_t_send_ns=np.frombuffer(s_t, np.int64),
            state_time_s=np.frombuffer(s_time, np.float64),
            state_success_rate=np.frombuffer(s_sr, np.float64),
            state_reflex=np.frombuffer(s_reflex, np.int8).astype(bool),
            state_mode=np.frombuffer(s_mode, np.int8),
            state_epoch=np.zeros(0, np.int64),
            answered=np.zeros(0, bool),
            answer_ns=np.zeros(0, np.int64),
            answers=np.zeros(0, np.int64),
            cmd_seq=np.frombuffer(c_seq, np.int64),
            cmd_state_seq=np.frombuffer(c_state, np.int64),
            cmd_t_send_ns=np.frombuffer(c_t, np.int64),
            controllers=list(controllers),
            health=[((t - start_ns) * 1e-9, h) for t, h in sorted(health, key=lambda x: x[0])],
            rejected=rejected,
        )
    )


def _pair(tl: Timeline) -> Timeline:
    """Sort both streams by send time, split the states into the robot's epochs and give
    every state its first answer (the earliest command of its epoch with its ``seq``)."""
    order = np.argsort(tl.state_t_send_ns, kind="stable")
    for name in _STATE_ARRAYS:
        setattr(tl, name, getattr(tl, name)[order])
    corder = np.argsort(tl.cmd_t_send_ns, kind="stable")
    tl.cmd_seq, tl.cmd_state_seq, tl.cmd_t_send_ns = (
        tl.cmd_seq[corder],
        tl.cmd_state_seq[corder],
        tl.cmd_t_send_ns[corder],
    )
    n = tl.n_states
    first = np.zeros(n, bool)  # the first state of each run of the robot
    first[:1] = True
    first[1:] = tl.state_seq[1:] <= tl.state_seq[:-1]
    tl.state_epoch = np.cumsum(first) - 1
    # a command belongs to the last epoch begun before it was sent (one sent before any
    # state of the span answers none of them: its key matches no state's)
    cmd_epoch = np.searchsorted(tl.state_t_send_ns[first], tl.cmd_t_send_ns, side="right") - 1
    shift = np.int64(1) << np.int64(40)
    state_key = tl.state_epoch * shift + tl.state_seq
    cmd_key = np.where(cmd_epoch >= 0, cmd_epoch * shift + tl.cmd_state_seq, -1)
    # the first command per key (commands are in send order: a stable sort keeps the first)
    ck_order = np.argsort(cmd_key, kind="stable")
    ck_sorted = cmd_key[ck_order]
    uniq, first_idx, counts = np.unique(ck_sorted, return_index=True, return_counts=True)
    pos = np.searchsorted(uniq, state_key)
    pos_c = np.minimum(pos, max(len(uniq) - 1, 0))
    found = (pos < len(uniq)) & (uniq[pos_c] == state_key) if len(uniq) else np.zeros(n, bool)
    answer = np.zeros(n, np.int64)
    answers = np.zeros(n, np.int64)
    if found.any():
        cmd_idx = ck_order[first_idx[pos_c[found]]]
        answer[found] = tl.cmd_t_send_ns[cmd_idx] - tl.state_t_send_ns[found]
        answers[found] = counts[pos_c[found]]
    tl.answered, tl.answer_ns, tl.answers = found, answer, answers
    tl.robot_outcome = robot_outcomes(
        tl.state_success_rate, tl.state_seq, tl.state_epoch, tl.state_mode == _MOVE
    )
    return tl


def robot_outcomes(
    success_rate: np.ndarray,
    seq: np.ndarray,
    epoch: np.ndarray,
    awaited: np.ndarray,
    window: int = SUCCESS_RATE_WINDOW,
) -> np.ndarray:
    """Which states the robot itself missed, read back from the success rate it sent.

    Each state carries the robot's ``success_rate``: the share of its last ``window`` closed
    cycles in which the command came in time, taken before the state's own cycle (a cycle is
    closed only for a state the robot awaited an answer to). So from one state to the next
    of the same run, ``window × Δrate`` is the outcome of the state's cycle minus that of the
    cycle ``window`` before: with the window known, the outcome follows. The window is known
    wherever the rate reads 1 (every cycle in it a hit), as it does most of the time, and is
    carried forward from there; where a step contradicts it (the robot's counters reset, a
    state missing from the recording), the outcomes are unknown until the rate reads 1 again.

    This is the robot's verdict, which the answer times cannot give: an answer sent in time
    can still reach the robot after its deadline.

    Args:
        success_rate, seq, epoch, awaited: per state, in send order (shape (n,)).
        window: the robot's success-rate window [cycles].

    Returns:
        Per state (int8): 1 the robot had its command in time, 0 it missed it, -1 unknown
        (not awaited, the last state of a run, or the window not known).
    """
    n = int(seq.shape[0])
    out = [-1] * n
    ok = np.rint(np.asarray(success_rate, np.float64) * window).astype(np.int64).tolist()
    seq_l, ep_l, aw = seq.tolist(), epoch.tolist(), np.asarray(awaited, bool).tolist()
    ring, pos, zeros, known = [1] * window, 0, 0, False
    for k in range(n - 1):
        if ep_l[k + 1] != ep_l[k]:  # a restarted robot: its window starts full again
            ring, pos, zeros, known = [1] * window, 0, 0, True
            continue
        if ok[k] == window:  # every cycle in the window a hit
            if zeros:
                ring, zeros = [1] * window, 0
            known = True
        if not aw[k]:
            continue  # no cycle closed for this state
        if seq_l[k + 1] != seq_l[k] + 1:
            known = False  # a state missing in between: its cycle unknown
            continue
        if not known:
            continue
        c = ring[pos] + ok[k + 1] - ok[k]
        if c not in (0, 1):
            known = False
            continue
        zeros += (c == 0) - (ring[pos] == 0)
        ring[pos] = c
        pos = (pos + 1) % window
        out[k] = c
    return np.asarray(out, np.int8)


# ---------------------------------------------------------------- what to say about it


@dataclass(frozen=True, slots=True)
class MissRun:
    """Consecutive states of one epoch that were late or unanswered (what the robot
    counts as consecutive misses; 20 trip its reflex).

    Attributes:
        t_s: the first state's time [s].
        tick: its robot tick.
        length: states in the run.
        late: how many were answered late.
        unanswered: how many were never answered.
        worst_answer_us: the latest answer in it [µs] (0 when none was answered).
    """

    t_s: float
    tick: int
    length: int
    late: int
    unanswered: int
    worst_answer_us: float

    def as_dict(self) -> dict[str, Any]:
        """The run for JSON."""
        return {
            "t_s": round(self.t_s, 4),
            "tick": self.tick,
            "length": self.length,
            "late": self.late,
            "unanswered": self.unanswered,
            "worst_answer_us": round(self.worst_answer_us, 1),
        }


def miss_runs(tl: Timeline) -> list[MissRun]:
    """Every run of missed states, in time order (a robot restart ends a run)."""
    if not tl.n_states:
        return []
    status = tl.status
    bad = (status == 1) | (status == 2)
    # a run starts at a missed state whose predecessor was not missed or was another epoch's,
    # and ends before a state that was not missed or is a new epoch's
    new_epoch = np.r_[True, np.diff(tl.state_epoch) != 0]
    starts = np.flatnonzero(bad & ~(np.r_[False, bad[:-1]] & ~new_epoch))
    ends = np.flatnonzero(bad & np.r_[~bad[1:] | new_epoch[1:], True]) + 1
    out = []
    t_s = tl.t_s
    for a, b in zip(starts, ends, strict=True):
        seg = status[a:b]
        answered = tl.answered[a:b]
        out.append(
            MissRun(
                t_s=float(t_s[a]),
                tick=int(tl.state_tick[a]),
                length=int(b - a),
                late=int(np.count_nonzero(seg == 1)),
                unanswered=int(np.count_nonzero(seg == 2)),
                worst_answer_us=float(tl.answer_ns[a:b][answered].max()) * 1e-3 if answered.any() else 0.0,
            )
        )
    return out


@dataclass(frozen=True, slots=True)
class Trip:
    """The robot's reflex switching on, and the states before it.

    The communication reflex trips after :data:`CONSECUTIVE_MISS_LIMIT` misses in a row, so
    the last that many awaited states before the trip are the ones the robot missed; the
    controller answered each of them late, never, or in time (and the answer reached the
    robot after its deadline).

    Attributes:
        t_s: the first state that carries the reflex [s].
        tick: its tick.
        reason: the robot's ``reflex_reason`` (from its next health message), ``""`` if none
            came.
        late, unanswered, in_time: of the awaited states before it (at most the limit).
        worst_answer_us: the latest answer among them [µs] (0 when none was answered).
    """

    t_s: float
    tick: int
    reason: str
    late: int
    unanswered: int
    in_time: int
    worst_answer_us: float

    def as_dict(self) -> dict[str, Any]:
        """The trip for JSON."""
        return {
            "t_s": round(self.t_s, 4),
            "tick": self.tick,
            "reason": self.reason,
            "before": {
                "late": self.late,
                "unanswered": self.unanswered,
                "in_time": self.in_time,
                "worst_answer_us": round(self.worst_answer_us, 1),
            },
        }


def trips(tl: Timeline) -> list[Trip]:
    """Every state at which the robot's reflex turns on (or a restarted robot starts in
    it), in time order."""
    if not tl.n_states:
        return []
    r = tl.state_reflex
    new_epoch = np.r_[True, np.diff(tl.state_epoch) != 0]
    on = np.flatnonzero(r & (new_epoch | ~np.r_[False, r[:-1]]))
    status, t_s = tl.status, tl.t_s
    period_s = tl.period_ns * 1e-9
    out = []
    for i in on:
        t = float(t_s[i])
        reason = next((h.reflex_reason for th, h in tl.health if th >= t - period_s and h.reflex), "")
        same = np.flatnonzero((tl.state_epoch[:i] == tl.state_epoch[i]) & (status[:i] != 3))
        before = same[-CONSECUTIVE_MISS_LIMIT:]
        seg = status[before]
        answered = before[tl.answered[before]]
        out.append(
            Trip(
                t_s=t,
                tick=int(tl.state_tick[i]),
                reason=reason,
                late=int(np.count_nonzero(seg == 1)),
                unanswered=int(np.count_nonzero(seg == 2)),
                in_time=int(np.count_nonzero(seg == 0)),
                worst_answer_us=_us(tl.answer_ns[answered].max()) if answered.size else 0.0,
            )
        )
    return out


def _us(ns: Any) -> float:
    """Nanoseconds as microseconds, to 0.1 µs."""
    return round(float(ns) * 1e-3, 1)


def _percentiles_us(values_ns: np.ndarray) -> dict[str, float]:
    """p50, p99 and max [µs] (zeros when there is nothing)."""
    if values_ns.size == 0:
        return {"p50": 0.0, "p99": 0.0, "max": 0.0}
    p50, p99 = np.percentile(values_ns, [50, 99])
    return {"p50": _us(p50), "p99": _us(p99), "max": _us(values_ns.max())}


def robot_count(tl: Timeline, a_s: float = -np.inf, b_s: float = np.inf) -> dict[str, Any]:
    """What the robot itself reported for ``[a_s, b_s)`` in its health messages: misses
    (its counter's growth from the last message before the span, or from the span's first
    one; a counter that drops was reset and counts from 0), the longest miss run and the
    lowest success rate it saw."""
    base: int | None = None
    misses, run, low, seen = 0, 0, 1.0, False
    for t, h in tl.health:
        if t < a_s:
            base = h.misses
            continue
        if t >= b_s:
            break
        if base is None:  # the span's first message, with none before it: counts from there
            base = h.misses
        seen = True
        misses += h.misses - base if h.misses >= base else h.misses
        base = h.misses
        run = max(run, h.miss_run_recent)
        low = min(low, h.success_rate_low)
    return {"misses": misses, "longest_run": run, "success_rate_min": round(low, 3), "reported": seen}


def _controller_misses(tl: Timeline) -> int:
    """States late or unanswered between the robot's first and last health message: the
    part of its reported misses (:func:`robot_count`, the same span) that the controller
    caused; the rest were answered in time and reached the robot after its deadline."""
    if not tl.health or not tl.n_states:
        return 0
    a, b = np.searchsorted(tl.t_s, [tl.health[0][0], tl.health[-1][0]])
    seg = tl.status[int(a) : int(b)]
    return int(np.count_nonzero((seg == 1) | (seg == 2)))


ROBOT_LATE_GAP = 1.1
"""A state that follows the one before by more than this many periods came late: the robot's
own loop was held up (on a miss it steps at its deadline and still publishes on time)."""


def robot_missed(tl: Timeline) -> dict[str, Any]:
    """The states the robot itself missed (:attr:`Timeline.robot_outcome`), by what the
    controller did: answered late, never, or in time (then the answer reached the robot
    after its deadline). For those answered in time: when the answers left the controller
    (against the answers to the states it did not miss), and how many of them the robot
    followed with a late state of its own (:data:`ROBOT_LATE_GAP`: its loop held up too).
    ``taken_though_sent_late``: answers sent after the deadline that the robot still took,
    having itself woken after its deadline to find them there."""
    outcome, status = tl.robot_outcome, tl.status
    missed, hit = outcome == 0, outcome == 1
    in_time = missed & (status == 0)
    nxt = np.zeros(tl.n_states, np.int64)
    if tl.n_states > 1:
        nxt[:-1] = np.diff(tl.state_t_send_ns)
    followed_late = in_time & (nxt > ROBOT_LATE_GAP * tl.period_ns)
    return {
        "known": int(np.count_nonzero(outcome >= 0)),
        "missed": int(np.count_nonzero(missed)),
        "answered_late": int(np.count_nonzero(missed & (status == 1))),
        "never_answered": int(np.count_nonzero(missed & (status == 2))),
        "answered_in_time": int(np.count_nonzero(in_time)),
        "answer_us_in_time_missed": _percentiles_us(tl.answer_ns[in_time]),
        "answer_us_hit": _percentiles_us(tl.answer_ns[hit & tl.answered]),
        "in_time_then_robot_late": int(np.count_nonzero(followed_late)),
        "taken_though_sent_late": int(np.count_nonzero(hit & (status == 1))),
    }


def summarise(tl: Timeline, *, bucket_s: float = 60.0) -> dict[str, Any]:
    """The whole timeline in numbers, and per ``bucket_s`` (a minute by default)."""
    if not bucket_s > 0:
        raise ParameterError("bucket_s", f"is {bucket_s}", "> 0 s")
    status, t_s = tl.status, tl.t_s
    runs = miss_runs(tl)
    same_epoch = np.diff(tl.state_epoch) == 0
    buckets = []
    if tl.n_states:
        edges = np.arange(0.0, max(0.0, float(t_s[-1])) + bucket_s, bucket_s)
        idx = np.searchsorted(t_s, edges)
        idx[0] = 0  # a state sent just before the recorder's first arrival: the first bucket
        for k in range(len(edges) - 1):
            a, b = int(idx[k]), int(idx[k + 1])
            if a == b:
                continue
            seg, answered = status[a:b], tl.answered[a:b]
            gaps = np.diff(tl.state_t_send_ns[a:b])[same_epoch[a : b - 1]]
            lo, hi = float(edges[k]), float(edges[k + 1])
            buckets.append(
                {
                    "t_s": round(lo, 3),
                    "states": b - a,
                    "late": int(np.count_nonzero(seg == 1)),
                    "unanswered": int(np.count_nonzero(seg == 2)),
                    "not_awaited": int(np.count_nonzero(seg == 3)),
                    "longest_run": max((r.length for r in runs if lo <= r.t_s < hi), default=0),
                    "answer_us": _percentiles_us(tl.answer_ns[a:b][answered]),
                    "max_state_gap_us": round(float(gaps.max()) * 1e-3, 1) if gaps.size else 0.0,
                    "robot": robot_count(tl, lo, hi),
                }
            )
    gaps_all = np.diff(tl.state_t_send_ns) if tl.n_states > 1 else np.zeros(0, np.int64)
    gaps_all[~same_epoch] = 0  # a restart is not a gap
    widest = int(np.argmax(gaps_all)) if gaps_all.size else -1
    return {
        "path": str(tl.path),
        "complete": tl.complete,
        "error": tl.error,
        "robot": {"id": tl.robot_id, "model": tl.model, "dof": tl.dof, "period_us": tl.period_ns / 1e3},
        "deadline_us": tl.deadline_ns / 1e3,
        "span_s": [round(float(t_s[0]), 3), round(float(t_s[-1]), 3)] if tl.n_states else [0.0, 0.0],
        "states": tl.n_states,
        "commands": int(tl.cmd_seq.shape[0]),
        "controllers": tl.controllers,
        "rejected": tl.rejected,
        "in_time": int(np.count_nonzero(status == 0)),
        "late": int(np.count_nonzero(status == 1)),
        "unanswered": int(np.count_nonzero(status == 2)),
        "not_awaited": int(np.count_nonzero(status == 3)),
        "answered": int(
            np.count_nonzero(tl.answered)
        ),  # awaited or not (the first answer meets an idle robot)
        "answered_more_than_once": int(np.count_nonzero(tl.answers > 1)),
        "answer_us": _percentiles_us(tl.answer_ns[tl.answered]),
        "max_state_gap_us": _us(gaps_all[widest]) if widest >= 0 else 0.0,
        "max_state_gap_t_s": round(float(t_s[widest + 1]), 4) if widest >= 0 else 0.0,
        "robot_restarts": int(tl.state_epoch[-1]) if tl.n_states else 0,
        "robot_reported": robot_count(tl) | {"cycles": tl.health[-1][1].cycles if tl.health else 0},
        "missed_by_the_controller_in_the_reported_span": _controller_misses(tl),
        "robot_missed": robot_missed(tl),
        "clock_warning": tl.clock_warning,
        "trips": [x.as_dict() for x in trips(tl)],
        "longest_runs": [r.as_dict() for r in sorted(runs, key=lambda r: (-r.length, r.t_s))[:10]],
        "buckets": buckets,
    }


def window(tl: Timeline, at_s: float, before_ms: float, after_ms: float) -> list[dict[str, Any]]:
    """One row per state and per health message in ``[at − before, at + after]``, in
    time order: what the robot sent, when it was answered, what it counted."""
    if not (before_ms >= 0 and after_ms >= 0):
        raise ParameterError("window", f"is -{before_ms}/+{after_ms} ms", "non-negative milliseconds")
    a, b = at_s - before_ms * 1e-3, at_s + after_ms * 1e-3
    t_s, status = tl.t_s, tl.status
    i0, i1 = (int(i) for i in np.searchsorted(t_s, [a, b], side="left"))
    rows: list[dict[str, Any]] = []
    for i in range(i0, i1):
        same = i > 0 and tl.state_epoch[i] == tl.state_epoch[i - 1]
        rows.append(
            {
                "t_s": round(float(t_s[i]), 6),
                "kind": "state",
                "seq": int(tl.state_seq[i]),
                "tick": int(tl.state_tick[i]),
                "gap_us": _us(tl.state_t_send_ns[i] - tl.state_t_send_ns[i - 1]) if same else None,
                "answer_us": _us(tl.answer_ns[i]) if tl.answered[i] else None,
                "answers": int(tl.answers[i]),
                "status": (IN_TIME, LATE, UNANSWERED, NOT_AWAITED)[int(status[i])],
                "mode": MODES[int(tl.state_mode[i])],
                "success_rate": round(float(tl.state_success_rate[i]), 3),
                "robot": _ROBOT_VERDICT[int(tl.robot_outcome[i])],
                "reflex": bool(tl.state_reflex[i]),
            }
        )
    for t, h in tl.health:
        if a <= t < b:
            rows.append(
                {
                    "t_s": round(t, 6),
                    "kind": "health",
                    "tick": h.tick,
                    "misses": h.misses,
                    "consecutive_misses": h.consecutive_misses,
                    "run_recent": h.miss_run_recent,
                    "success_rate_low": round(h.success_rate_low, 3),
                    "reflex": h.reflex,
                    "reflex_reason": h.reflex_reason,
                }
            )
    rows.sort(key=lambda r: float(r["t_s"]))
    return rows
