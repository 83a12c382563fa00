"""Every message survives encode → decode; the reusable encoders match the generic ones."""

from __future__ import annotations

import dataclasses
import sys
import threading
from typing import Any

import msgpack
import numpy as np
import pytest
from contract_samples import DOF, KINDS, codecs, sample_messages, sample_state
from hypothesis import given, settings
from hypothesis import strategies as st

from rabic_contract import codec
from rabic_contract.errors import DecodeError, ParameterError
from rabic_contract.messages import SCHEMA_VERSION, CommandMsg, StateMsg, TelemetryMsg
from rabic_contract.robot import MODES, RobotState


def assert_same(a: Any, b: Any, where: str = "") -> None:
    """Field-by-field equality that understands numpy arrays and nested dataclasses."""
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            assert_same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=where)
        assert np.asarray(a).shape == np.asarray(b).shape, where
    else:
        assert a == b, where


@pytest.mark.parametrize("kind", KINDS)
def test_every_message_round_trips(kind: str) -> None:
    c = codecs()[kind]
    msg = sample_messages()[kind]
    data = c.encode(msg)
    assert isinstance(data, bytes)
    m = msgpack.unpackb(data)
    assert m["v"] == SCHEMA_VERSION
    assert m["kind"] == kind
    assert_same(c.decode(data), msg, kind)


@pytest.mark.parametrize("kind", KINDS)
def test_decoders_accept_bytearray_and_memoryview(kind: str) -> None:
    c = codecs()[kind]
    data = c.encode(sample_messages()[kind])
    assert_same(c.decode(bytearray(data)), c.decode(data))
    assert_same(c.decode(memoryview(data)), c.decode(data))


def test_pd_telemetry_round_trips_without_rabic_fields() -> None:
    full = sample_messages()["telemetry"]
    assert isinstance(full, TelemetryMsg)
    pd = dataclasses.replace(
        full,
        controller="pd",
        theta_r_rad=None,
        xi1=None,
        xi2=None,
        z=None,
        phi_hat=None,
        psi_hat=None,
    )
    data = codec.encode_telemetry(pd)
    assert "phi_hat" not in msgpack.unpackb(data)
    decoded = codec.decode_telemetry(data)
    assert_same(decoded, pd)
    assert decoded.n_terms == 0


def test_pd_telemetry_accepts_empty_rabic_fields() -> None:
    m = msgpack.unpackb(codec.encode_telemetry(sample_messages()["telemetry"]))
    m["controller"] = "pd"
    for key in ("theta_r_rad", "xi1", "xi2", "z", "phi_hat", "psi_hat"):
        m[key] = b""
    decoded = codec.decode_telemetry(msgpack.packb(m))
    assert decoded.phi_hat is None
    assert decoded.xi1 is None


def test_phi_hat_is_row_major_dof_by_n_terms() -> None:
    msg = sample_messages()["telemetry"]
    assert isinstance(msg, TelemetryMsg)
    assert msg.phi_hat is not None
    m = msgpack.unpackb(codec.encode_telemetry(msg))
    flat = np.frombuffer(m["phi_hat"], dtype="<f8")
    n_terms = m["n_terms"]
    assert flat[1 * n_terms + 2] == msg.phi_hat[1, 2]


def test_meta_keeps_infinite_limits() -> None:
    msg = sample_messages()["meta"]
    meta = dataclasses.replace(
        msg.meta,
        q_min_rad=(-np.inf,) * DOF,
        q_max_rad=(np.inf,) * DOF,
        tau_rate_max_Nm_per_s=(np.inf,) * DOF,
        dq_max_rad_per_s=(np.inf,) * DOF,
    )
    decoded = codec.decode_meta(codec.encode_meta(dataclasses.replace(msg, meta=meta)))
    assert decoded.meta == meta


def test_decoded_arrays_are_float64_read_only() -> None:
    msg = codec.decode_state(codec.encode_state(sample_messages()["state"]))
    assert msg.state.q_rad.dtype == np.float64
    with pytest.raises(ValueError, match="read-only"):
        msg.state.q_rad[0] = 1.0
    assert msg.state.pose_ee.shape == (16,)


# ---------------------------------------------------------------- reusable encoders

finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False)


@st.composite
def states(draw: st.DrawFn) -> RobotState:
    dof = draw(st.integers(1, 12))

    def vec(n: int) -> np.ndarray:
        return np.array(draw(st.lists(finite, min_size=n, max_size=n)))

    return RobotState(
        dof=dof,
        tick=draw(st.integers(0, 2**64 - 1)),
        time_s=draw(st.floats(0, 1e6)),
        q_rad=vec(dof),
        dq_rad_per_s=vec(dof),
        tau_cmd_Nm=vec(dof),
        tau_measured_Nm=vec(dof),
        tau_ext_Nm=vec(dof),
        pose_ee=vec(16),
        contact_force_N=draw(st.floats(0, 1e4)),
        mode=draw(st.sampled_from(MODES)),
        reflex=draw(st.booleans()),
        torque_limited=draw(st.booleans()),
        success_rate=draw(st.floats(0, 1)),
    )


u64 = st.integers(0, 2**64 - 1)


@settings(deadline=None)
@given(state=states(), seq=u64, t_send_ns=u64)
def test_state_encoder_matches_generic_encoder(state: RobotState, seq: int, t_send_ns: int) -> None:
    enc = codec.StateEncoder("fr3", state.dof)
    fast = enc.encode(state, seq, t_send_ns)
    generic = codec.encode_state(StateMsg("fr3", seq, t_send_ns, state))
    assert msgpack.unpackb(fast) == msgpack.unpackb(generic)
    decoded = codec.decode_state(fast, state.dof)
    assert decoded.seq == seq
    assert decoded.t_send_ns == t_send_ns
    assert_same(decoded.state, state)


@settings(deadline=None)
@given(
    tau=st.lists(finite, min_size=1, max_size=12),
    state_seq=u64,
    seq=u64,
    t_send_ns=u64,
)
def test_command_encoder_matches_generic_encoder(
    tau: list[float], state_seq: int, seq: int, t_send_ns: int
) -> None:
    arr = np.array(tau)
    enc = codec.CommandEncoder("ctl", arr.size)
    fast = enc.encode(arr, state_seq, seq, t_send_ns)
    generic = codec.encode_command(CommandMsg("ctl", seq, t_send_ns, state_seq, arr))
    assert msgpack.unpackb(fast) == msgpack.unpackb(generic)
    assert_same(codec.decode_command(fast, arr.size), CommandMsg("ctl", seq, t_send_ns, state_seq, arr))


def _outcome(decode: Any, data: bytes) -> tuple[str, Any]:
    """What a decoder makes of ``data``: ("ok", message) or ("error", (reason, text))."""
    try:
        return "ok", decode(data)
    except DecodeError as exc:
        return "error", (exc.reason, str(exc))


def _same_outcome(data: bytes, dec: codec.StateDecoder | codec.CommandDecoder) -> None:
    """The fixed-layout decoder ``dec`` makes of ``data`` what the generic decoder makes of it."""
    generic_decode = codec.decode_state if isinstance(dec, codec.StateDecoder) else codec.decode_command
    fast, generic = _outcome(dec.decode, data), _outcome(lambda b: generic_decode(b, dec.dof), data)
    assert fast[0] == generic[0], (fast, generic)
    if fast[0] == "ok":
        assert_same(fast[1], generic[1])
    else:
        assert fast[1] == generic[1]


@settings(deadline=None)
@given(state=states(), seq=u64, t_send_ns=u64)
def test_state_decoder_reads_the_encoders_layout_as_decode_state(
    state: RobotState, seq: int, t_send_ns: int
) -> None:
    data = codec.StateEncoder("fr3", state.dof).encode(state, seq, t_send_ns)
    dec = codec.StateDecoder("fr3", state.dof)
    _same_outcome(data, dec)
    assert_same(dec.decode(data), StateMsg("fr3", seq, t_send_ns, state))


def test_state_decoder_takes_its_fast_path_on_the_encoders_layout(monkeypatch: pytest.MonkeyPatch) -> None:
    data = codec.StateEncoder("fr3", DOF).encode(sample_state(), 3, 4)
    generic = codec.encode_state(StateMsg("fr3", 3, 4, sample_state()))
    dec = codec.StateDecoder("fr3", DOF)
    calls: list[bytes] = []
    real = codec.decode_state

    def counted(b: bytes, dof: int | None = None) -> StateMsg:
        calls.append(b)
        return real(b, dof)

    monkeypatch.setattr(codec, "decode_state", counted)
    assert dec.decode(data).seq == 3 and not calls  # read without the generic decoder
    assert_same(dec.decode(generic), real(generic, DOF))  # another layout: the generic one
    assert calls == [generic]
    other = codec.StateEncoder("fr2", DOF).encode(sample_state(), 3, 4)  # another robot's
    assert dec.decode(other).robot_id == "fr2" and calls[-1] == other


def _corrupted(dof: int) -> list[bytes]:
    """Payloads of the fixed layout with one value out of the contract each, and broken frames."""
    enc = codec.StateEncoder("fr3", dof)
    good = sample_state(dof)
    out = []
    for field, value in [
        ("time_s", -1.0),
        ("time_s", float("nan")),
        ("time_s", float("inf")),
        ("contact_force_N", -0.5),
        ("contact_force_N", float("inf")),
        ("success_rate", 1.5),
        ("success_rate", -0.1),
        ("success_rate", float("nan")),
    ]:
        out.append(enc.encode(dataclasses.replace(good, **{field: value}), 1, 2))
    for field in ("q_rad", "dq_rad_per_s", "tau_cmd_Nm", "tau_measured_Nm", "tau_ext_Nm", "pose_ee"):
        for bad in (float("nan"), float("inf"), -float("inf"), 1e7):
            arr = getattr(good, field).copy()
            arr[-1] = bad
            out.append(enc.encode(dataclasses.replace(good, **{field: arr}), 1, 2))
    data = enc.encode(good, 1, 2)
    out += [data[:-1], data + b"\x00", data[: len(data) // 2], b"", b"\xc0"]
    for mode in MODES:
        out.append(enc.encode(dataclasses.replace(good, mode=mode), 1, 2))
    return out


def test_state_decoder_rejects_what_decode_state_rejects_with_the_same_error() -> None:
    dec = codec.StateDecoder("fr3", DOF)
    for data in _corrupted(DOF):
        _same_outcome(data, dec)


@settings(deadline=None, max_examples=300)
@given(pos=st.integers(0, 10_000), byte=st.integers(0, 255), seed=st.integers(0, 3))
def test_state_decoder_agrees_with_decode_state_on_any_changed_byte(pos: int, byte: int, seed: int) -> None:
    data = bytearray(codec.StateEncoder("fr3", DOF).encode(sample_state(seed=seed), 7, 8))
    data[pos % len(data)] = byte  # a key, a type tag, a size, a value or the mode
    _same_outcome(bytes(data), codec.StateDecoder("fr3", DOF))


@settings(deadline=None)
@given(tau=st.lists(finite, min_size=1, max_size=12), state_seq=u64, seq=u64, t_send_ns=u64)
def test_command_decoder_reads_the_encoders_layout_as_decode_command(
    tau: list[float], state_seq: int, seq: int, t_send_ns: int
) -> None:
    arr = np.array(tau)
    data = codec.CommandEncoder("rabic@fr3", arr.size).encode(arr, state_seq, seq, t_send_ns)
    dec = codec.CommandDecoder("rabic@fr3", arr.size)
    _same_outcome(data, dec)
    assert_same(dec.decode(data), CommandMsg("rabic@fr3", seq, t_send_ns, state_seq, arr))


def test_command_decoder_takes_its_fast_path_and_hands_the_rest_on(monkeypatch: pytest.MonkeyPatch) -> None:
    tau = np.linspace(-3.0, 3.0, DOF)
    data = codec.CommandEncoder("ctl", DOF).encode(tau, 5, 6, 7)
    calls: list[bytes] = []
    real = codec.decode_command

    def counted(b: bytes, dof: int) -> CommandMsg:
        calls.append(b)
        return real(b, dof)

    monkeypatch.setattr(codec, "decode_command", counted)
    dec = codec.CommandDecoder("ctl", DOF)
    assert dec.decode(data).state_seq == 5 and not calls
    generic = codec.encode_command(CommandMsg("ctl", 6, 7, 5, tau))
    other = codec.CommandEncoder("ctm", DOF).encode(tau, 5, 6, 7)  # same length, another sender
    assert_same(dec.decode(generic), real(generic, DOF))
    assert dec.decode(other).controller_id == "ctm"
    assert calls == [generic, other]
    for bad in (float("nan"), float("inf"), 1e7):  # out of the contract: the generic decoder's error
        t = tau.copy()
        t[2] = bad
        _same_outcome(codec.CommandEncoder("ctl", DOF).encode(t, 5, 6, 7), dec)
    for broken in (
        data[:-1],
        data + b"\x00",
        b"",
        codec.CommandEncoder("ctl", DOF + 1).encode(np.zeros(DOF + 1), 1, 2),
    ):
        _same_outcome(broken, dec)


@settings(deadline=None, max_examples=300)
@given(pos=st.integers(0, 10_000), byte=st.integers(0, 255))
def test_command_decoder_agrees_with_decode_command_on_any_changed_byte(pos: int, byte: int) -> None:
    data = bytearray(codec.CommandEncoder("ctl", DOF).encode(np.linspace(-1.0, 1.0, DOF), 3, 4, 5))
    data[pos % len(data)] = byte
    _same_outcome(bytes(data), codec.CommandDecoder("ctl", DOF))


def test_reused_encoder_does_not_change_earlier_output() -> None:
    enc = codec.StateEncoder("fr3", DOF)
    s = sample_state()
    first = enc.encode(s, 1, 100)
    copy = bytes(first)
    s2 = sample_state(seed=5)
    s2.mode = "reflex"
    second = enc.encode(s2, 2, 200)
    assert first == copy
    assert codec.decode_state(second).state.mode == "reflex"
    assert codec.decode_state(first).state.mode == "move"


def test_encoders_default_send_time_is_monotonic_now() -> None:
    import time

    before = time.monotonic_ns()
    msg = codec.decode_state(codec.StateEncoder("fr3", DOF).encode(sample_state(), 0))
    cmd = codec.decode_command(codec.CommandEncoder("c", DOF).encode(np.zeros(DOF), 0, 0), DOF)
    after = time.monotonic_ns()
    assert before <= msg.t_send_ns <= cmd.t_send_ns <= after


def test_command_encoder_converts_other_dtypes() -> None:
    enc = codec.CommandEncoder("c", 3)
    out = codec.decode_command(enc.encode(np.array([1, 2, 3], dtype=np.float32), 0, 0), 3)
    np.testing.assert_array_equal(out.tau_Nm, [1.0, 2.0, 3.0])


@pytest.mark.parametrize("bad", [-1, 2**64])
def test_encoders_reject_out_of_range_seq(bad: int) -> None:
    with pytest.raises(ParameterError):
        codec.StateEncoder("fr3", DOF).encode(sample_state(), bad)
    with pytest.raises(ParameterError):
        codec.CommandEncoder("c", DOF).encode(np.zeros(DOF), 0, bad)


def test_encoders_reject_wrong_shapes_and_modes() -> None:
    enc = codec.StateEncoder("fr3", DOF)
    with pytest.raises(ParameterError):
        enc.encode(sample_state(dof=6), 0)
    s = sample_state()
    s.q_rad = np.zeros(1)  # would broadcast silently without the shape check
    with pytest.raises(ParameterError):
        enc.encode(s, 0)
    s = sample_state()
    s.mode = "dancing"
    with pytest.raises(ParameterError):
        enc.encode(s, 0)
    with pytest.raises(ParameterError):
        codec.CommandEncoder("c", DOF).encode(np.zeros(DOF + 1), 0, 0)
    with pytest.raises(ParameterError):
        codec.StateEncoder("bad/id", DOF)
    with pytest.raises(ParameterError):
        codec.CommandEncoder("", DOF)


def test_encode_control_rejects_unknown_verb_and_stray_arg() -> None:
    from rabic_contract.messages import ControlMsg

    with pytest.raises(ParameterError):
        codec.encode_control(ControlMsg("op", 0, 0, "explode"))
    with pytest.raises(ParameterError):
        codec.encode_control(ControlMsg("op", 0, 0, "estop", arg="now"))
    with pytest.raises(ParameterError):
        codec.encode_control(ControlMsg("op", 0, 0, "switch_controller", arg="lqr"))


# ---------------------------------------------------------------- reject counter


def test_reject_counter_counts_by_reason_and_total() -> None:
    counter = codec.RejectCounter()
    for data in (b"\xc1", b"\x01", msgpack.packb({"v": 99})):
        try:
            codec.decode_command(data, DOF)
        except DecodeError as exc:
            counter.add(exc)
    counter.add("lease")
    assert counter.counts == {"malformed": 2, "version": 1, "lease": 1}
    assert counter.total == 4
    assert counter["dof"] == 0
    snap = counter.snapshot()
    counter.clear()
    assert counter.total == 0
    assert not counter.counts
    assert snap["malformed"] == 2


def test_reject_counter_loses_no_count_across_threads() -> None:
    """The robot counts rejections on three threads at once (commands on Zenoh's network
    thread, control puts and control queries each on a Python thread of their own): a
    fuzz run in CI lost 2 of ~1 000 "range" counts to unlocked read-add-writes. Here the
    interpreter switches threads every microsecond, inside the increment if it can."""
    counter = codec.RejectCounter()
    threads, per_thread = 4, 20_000
    start = threading.Barrier(threads)

    def hammer(i: int) -> None:
        start.wait()
        for _ in range(per_thread):
            counter.add("range" if i % 2 else DecodeError("range", "shared reason"))
            counter.add(f"own-{i}")

    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    try:
        workers = [threading.Thread(target=hammer, args=(i,)) for i in range(threads)]
        for w in workers:
            w.start()
        for w in workers:
            w.join(timeout=60)
    finally:
        sys.setswitchinterval(interval)
    assert not any(w.is_alive() for w in workers)
    assert counter["range"] == threads * per_thread
    assert all(counter[f"own-{i}"] == per_thread for i in range(threads))
    assert counter.total == 2 * threads * per_thread


def test_hot_path_codec_is_not_grossly_slow() -> None:
    """A breakage guard, not a speed goal (bench_contract_codec.py prints the figures).

    Measured ~16 µs (state) and ~6 µs (command) per encode+decode on a 2-core machine;
    200 µs (a fifth of the 1 ms period) only fails on an accidental slow path.
    """
    import statistics
    import time

    state = sample_state()
    s_enc = codec.StateEncoder("fr3", DOF)
    c_enc = codec.CommandEncoder("ctl", DOF)
    tau = np.zeros(DOF)
    samples_state, samples_cmd = [], []
    for _ in range(200):
        t0 = time.perf_counter_ns()
        codec.decode_state(s_enc.encode(state, 1), DOF)
        t1 = time.perf_counter_ns()
        codec.decode_command(c_enc.encode(tau, 1, 1), DOF)
        t2 = time.perf_counter_ns()
        samples_state.append(t1 - t0)
        samples_cmd.append(t2 - t1)
    assert statistics.median(samples_state) < 200_000
    assert statistics.median(samples_cmd) < 200_000
