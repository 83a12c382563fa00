"""Decoders reject every input that does not match the contract with the right reason.

Whatever the bytes, a decoder returns a message or raises ``DecodeError`` whose reason is
one of ``REJECT_REASONS``: never another exception type.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import msgpack
import pytest
from contract_samples import DOF, KINDS, OPTIONAL_FIELDS, codecs, pack, valid_map
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rabic_contract import codec
from rabic_contract.errors import DecodeError
from rabic_contract.messages import TAU_SANITY_NM

CODECS = codecs()
FUZZ = settings(deadline=None, max_examples=200, suppress_health_check=[HealthCheck.too_slow])


def reason_of(decode: Callable[[bytes], Any], data: bytes) -> str | None:
    """The rejection reason, or ``None`` if the decoder accepted ``data``.

    Any exception other than ``DecodeError`` propagates and fails the test.
    """
    try:
        decode(data)
    except DecodeError as exc:
        error = exc
    else:
        return None
    assert error.reason in codec.REJECT_REASONS, error
    assert str(error).startswith(f"{error.reason}: ")
    return error.reason


def field_cases(category: str) -> list[tuple[str, str]]:
    return [(kind, key) for kind in KINDS for key, cat in CODECS[kind].fields.items() if cat == category]


ALL_FIELDS = [(kind, key) for kind in KINDS for key in CODECS[kind].fields]
ARRAY_FIELDS = [(kind, key) for kind in KINDS for key in CODECS[kind].arrays]


# ---------------------------------------------------------------- arbitrary input

msgpack_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**64 - 1)
    | st.floats()
    | st.text(max_size=8)
    | st.binary(max_size=64),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4)
    ),
    max_leaves=12,
)


@FUZZ
@given(kind=st.sampled_from(KINDS), data=st.binary(max_size=800))
def test_random_bytes_raise_only_decode_error(kind: str, data: bytes) -> None:
    reason_of(CODECS[kind].decode, data)


@FUZZ
@given(kind=st.sampled_from(KINDS), value=msgpack_values)
def test_random_msgpack_values_raise_only_decode_error(kind: str, value: object) -> None:
    assert reason_of(CODECS[kind].decode, pack(value)) is not None


@FUZZ
@given(
    kind=st.sampled_from(KINDS),
    changes=st.dictionaries(st.text(max_size=16), msgpack_values, max_size=3),
    data=st.data(),
)
def test_tampered_messages_raise_only_decode_error(
    kind: str, changes: dict[str, Any], data: st.DataObject
) -> None:
    m = valid_map(kind)
    # replace real fields too, not only random new keys
    for key in data.draw(st.lists(st.sampled_from(sorted(m)), max_size=3)):
        m[key] = data.draw(msgpack_values)
    m.update(changes)
    reason_of(CODECS[kind].decode, pack(m))


@pytest.mark.parametrize("kind", KINDS)
def test_every_truncation_is_malformed(kind: str) -> None:
    data = pack(valid_map(kind))
    for cut in range(len(data)):
        assert reason_of(CODECS[kind].decode, data[:cut]) == "malformed", cut


@pytest.mark.parametrize("kind", KINDS)
def test_trailing_bytes_are_malformed(kind: str) -> None:
    data = pack(valid_map(kind))
    assert reason_of(CODECS[kind].decode, data + b"\x00") == "malformed"
    assert reason_of(CODECS[kind].decode, data + data) == "malformed"


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("value", [None, 1, 1.5, "state", b"x", [1, 2], True])
def test_non_map_is_malformed(kind: str, value: object) -> None:
    assert reason_of(CODECS[kind].decode, pack(value)) == "malformed"


INFERRING_DECODERS = {
    "state": codec.decode_state,
    "telemetry": codec.decode_telemetry,
}


@FUZZ
@given(kind=st.sampled_from(sorted(INFERRING_DECODERS)), data=st.binary(max_size=800))
def test_random_bytes_dof_inferred(kind: str, data: bytes) -> None:
    reason_of(INFERRING_DECODERS[kind], data)


@pytest.mark.parametrize("kind", sorted(INFERRING_DECODERS))
def test_every_truncation_is_malformed_dof_inferred(kind: str) -> None:
    data = pack(valid_map(kind))
    assert reason_of(INFERRING_DECODERS[kind], data) is None
    for cut in range(len(data)):
        assert reason_of(INFERRING_DECODERS[kind], data[:cut]) == "malformed", cut


def test_non_bytes_input_is_malformed() -> None:
    assert reason_of(codecs()["state"].decode, "not bytes") == "malformed"  # type: ignore[arg-type]


# ---------------------------------------------------------------- version and kind


@FUZZ
@given(kind=st.sampled_from(KINDS), version=st.integers(-(2**63), 2**64 - 1).filter(lambda v: v != 1))
def test_unknown_schema_version_is_rejected(kind: str, version: int) -> None:
    m = valid_map(kind)
    m["v"] = version
    assert reason_of(CODECS[kind].decode, pack(m)) == "version"


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("other", KINDS)
def test_message_of_another_kind_is_rejected(kind: str, other: str) -> None:
    if kind != other:
        assert reason_of(CODECS[kind].decode, pack(valid_map(other))) == "kind"


@FUZZ
@given(kind=st.sampled_from(KINDS), name=st.text(max_size=12))
def test_unknown_kind_string_is_rejected(kind: str, name: str) -> None:
    m = valid_map(kind)
    m["kind"] = name
    assert reason_of(CODECS[kind].decode, pack(m)) == (None if name == kind else "kind")


def test_extra_fields_are_ignored() -> None:
    for kind in KINDS:
        m = valid_map(kind)
        m["future_field"] = [1, 2, 3]
        assert reason_of(CODECS[kind].decode, pack(m)) is None, kind


# ---------------------------------------------------------------- missing and wrong types


@pytest.mark.parametrize(("kind", "key"), ALL_FIELDS)
def test_missing_field_is_rejected(kind: str, key: str) -> None:
    m = valid_map(kind)
    del m[key]
    assert reason_of(CODECS[kind].decode, pack(m)) == "missing" or key in OPTIONAL_FIELDS.get(kind, ())


def test_health_recent_figures_may_be_absent() -> None:
    m = valid_map("health")
    del m["success_rate_min_recent"], m["consecutive_misses_max_recent"]
    h = codec.decode_health(pack(m))
    assert h.success_rate_min_recent is None and h.consecutive_misses_max_recent is None
    assert "success_rate_min_recent" not in msgpack.unpackb(codec.encode_health(h))


def test_control_arg_may_be_absent() -> None:
    m = valid_map("control")
    del m["arg"]
    assert reason_of(codec.decode_control, pack(m)) == "range"  # switch_controller needs it
    m["verb"] = "estop"
    assert codec.decode_control(pack(m)).arg == ""


WRONG_VALUES: dict[str, list[object]] = {
    "uint": [1.0, "1", b"\x01", True, None, [1], {"a": 1}],
    "float": ["1.0", b"\x00" * 8, True, None, [1.0], {"a": 1.0}],
    "bool": [0, 1, "true", None, 1.0, b"\x01"],
    "str": [1, b"fr3", None, True, ["fr3"], 1.5],
    "bin": [[0.0] * DOF, "abc", 1, None, True, {"0": 1.0}],
    "map": [[1, 2], 1, "x", None, b"\x80"],
    "strlist": ["j1", [1, 2], b"x", None, {"a": "b"}],
}


@pytest.mark.parametrize(("kind", "key"), ALL_FIELDS)
def test_wrong_type_is_rejected(kind: str, key: str) -> None:
    for bad in WRONG_VALUES[CODECS[kind].fields[key]]:
        m = valid_map(kind)
        m[key] = bad
        assert reason_of(CODECS[kind].decode, pack(m)) == "type", (key, bad)


@pytest.mark.parametrize(("kind", "key"), ARRAY_FIELDS)
def test_array_of_partial_float64_is_type(kind: str, key: str) -> None:
    m = valid_map(kind)
    m[key] = m[key][:-3]
    assert reason_of(CODECS[kind].decode, pack(m)) == "type"


def test_float_fields_accept_integers() -> None:
    m = valid_map("state")
    m["time_s"] = 2
    m["success_rate"] = 1
    msg = codec.decode_state(pack(m))
    assert msg.state.time_s == 2.0
    assert isinstance(msg.state.time_s, float)


@pytest.mark.parametrize("key", ["rejected", "rtt_us"])
def test_bad_entries_inside_health_maps(key: str) -> None:
    m = valid_map("health")
    m[key] = {**m[key], "p50" if key == "rtt_us" else "dof": "many"}
    assert reason_of(codec.decode_health, pack(m)) == "type"
    m[key] = {**valid_map("health")[key], "count" if key == "rtt_us" else "dof": -1}
    assert reason_of(codec.decode_health, pack(m)) == "range"


def test_non_str_reason_in_rejected_is_type() -> None:
    m = valid_map("health")
    m["rejected"] = {1: 2}
    # the decoder's msgpack refuses non-str/bin map keys (strict_map_key): malformed
    assert reason_of(codec.decode_health, msgpack.packb(m)) == "malformed"
    m["rejected"] = {b"dof": 2}
    assert reason_of(codec.decode_health, msgpack.packb(m)) == "type"


# ---------------------------------------------------------------- non-finite values


@pytest.mark.parametrize(("kind", "key"), field_cases("float"))
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_scalars_are_rejected(kind: str, key: str, bad: float) -> None:
    m = valid_map(kind)
    m[key] = bad
    assert reason_of(CODECS[kind].decode, pack(m)) == "non_finite"


@FUZZ
@given(
    case=st.sampled_from([c for c in ARRAY_FIELDS if c[0] != "meta"]),
    bad=st.sampled_from([math.nan, math.inf, -math.inf]),
    data=st.data(),
)
def test_non_finite_array_values_are_rejected(case: tuple[str, str], bad: float, data: st.DataObject) -> None:
    import numpy as np

    kind, key = case
    m = valid_map(kind)
    values = np.frombuffer(m[key], dtype="<f8").copy()
    values[data.draw(st.integers(0, values.size - 1))] = bad
    m[key] = values.tobytes()
    assert reason_of(CODECS[kind].decode, pack(m)) == "non_finite"


@pytest.mark.parametrize("field", ["p50", "p99", "max"])
def test_non_finite_latency_is_rejected(field: str) -> None:
    m = valid_map("health")
    m["jitter_us"][field] = math.nan
    assert reason_of(codec.decode_health, pack(m)) == "non_finite"


@pytest.mark.parametrize(
    ("key", "value", "reason"),
    [
        ("tau_max_Nm", math.nan, "non_finite"),
        ("tau_max_Nm", math.inf, "non_finite"),
        ("tau_rate_max_Nm_per_s", math.nan, "non_finite"),
        ("tau_rate_max_Nm_per_s", math.inf, None),
        ("tau_rate_max_Nm_per_s", -math.inf, "range"),
        ("q_min_rad", -math.inf, None),
        ("q_min_rad", math.inf, "range"),
        ("q_max_rad", math.inf, None),
        ("q_max_rad", -math.inf, "range"),
        ("q_max_rad", math.nan, "non_finite"),
        ("dq_max_rad_per_s", math.inf, None),
        ("dq_max_rad_per_s", 0.0, "range"),
        ("tau_max_Nm", 0.0, "range"),
        ("tau_max_Nm", 2 * TAU_SANITY_NM, "range"),
        ("q_min_rad", 3.5, "range"),  # above q_max
    ],
)
def test_meta_limits(key: str, value: float, reason: str | None) -> None:
    import numpy as np

    m = valid_map("meta")
    values = np.frombuffer(m[key], dtype="<f8").copy()
    values[2] = value
    m[key] = values.tobytes()
    assert reason_of(codec.decode_meta, pack(m)) == reason


# ---------------------------------------------------------------- dof


@FUZZ
@given(case=st.sampled_from(ARRAY_FIELDS), delta=st.integers(-DOF, 8).filter(bool))
def test_wrong_array_length_is_dof(case: tuple[str, str], delta: int) -> None:
    kind, key = case
    m = valid_map(kind)
    n = len(m[key]) // 8 + delta
    if n < 0:
        return
    m[key] = bytes(8 * n)  # for RABIC telemetry an empty RABIC field is a wrong length too
    assert reason_of(CODECS[kind].decode, pack(m)) == "dof"


@pytest.mark.parametrize("dof", [1, 6, 8, 9])
def test_decoding_with_another_expected_dof_is_dof(dof: int) -> None:
    assert reason_of(lambda b: codec.decode_command(b, dof), pack(valid_map("command"))) == "dof"
    assert reason_of(lambda b: codec.decode_state(b, dof), pack(valid_map("state"))) == "dof"
    assert reason_of(lambda b: codec.decode_telemetry(b, dof), pack(valid_map("telemetry"))) == "dof"


def test_meta_joint_names_must_match_dof() -> None:
    m = valid_map("meta")
    m["joint_names"] = m["joint_names"][:-1]
    assert reason_of(codec.decode_meta, pack(m)) == "dof"
    m = valid_map("meta")
    m["dof"] = DOF + 1
    assert reason_of(codec.decode_meta, pack(m)) == "dof"


def test_phi_hat_length_must_match_n_terms() -> None:
    m = valid_map("telemetry")
    m["n_terms"] = 4
    assert reason_of(codec.decode_telemetry, pack(m)) == "dof"
    m["n_terms"] = 0
    assert reason_of(codec.decode_telemetry, pack(m)) == "range"


def test_pd_telemetry_with_wrong_length_optional_array_is_dof() -> None:
    m = valid_map("telemetry")
    m["controller"] = "pd"
    m["xi1"] = bytes(8 * (DOF + 1))
    assert reason_of(codec.decode_telemetry, pack(m)) == "dof"


def test_state_with_empty_arrays_is_dof() -> None:
    m = valid_map("state")
    for key in ("q_rad", "dq_rad_per_s", "tau_cmd_Nm", "tau_measured_Nm", "tau_ext_Nm"):
        m[key] = b""
    assert reason_of(codec.decode_state, pack(m)) == "dof"


# ---------------------------------------------------------------- ranges

TORQUE_FIELDS = [
    ("state", "tau_cmd_Nm"),
    ("state", "tau_measured_Nm"),
    ("state", "tau_ext_Nm"),
    ("command", "tau_Nm"),
    ("telemetry", "tau_Nm"),
]


@FUZZ
@given(
    case=st.sampled_from(TORQUE_FIELDS),
    magnitude=st.floats(min_value=TAU_SANITY_NM, max_value=1e308, exclude_min=True),
    sign=st.sampled_from([1.0, -1.0]),
    data=st.data(),
)
def test_absurd_torques_are_range(
    case: tuple[str, str], magnitude: float, sign: float, data: st.DataObject
) -> None:
    import numpy as np

    kind, key = case
    m = valid_map(kind)
    values = np.frombuffer(m[key], dtype="<f8").copy()
    values[data.draw(st.integers(0, values.size - 1))] = sign * magnitude
    m[key] = values.tobytes()
    assert reason_of(CODECS[kind].decode, pack(m)) == "range"


def test_torque_at_the_sanity_bound_is_accepted() -> None:
    import numpy as np

    m = valid_map("command")
    m["tau_Nm"] = np.full(DOF, -TAU_SANITY_NM).tobytes()
    assert reason_of(CODECS["command"].decode, pack(m)) is None


@FUZZ
@given(case=st.sampled_from(field_cases("uint")), value=st.integers(-(2**63), -1))
def test_negative_integers_are_range(case: tuple[str, str], value: int) -> None:
    kind, key = case
    m = valid_map(kind)
    m[key] = value
    expected = "version" if key == "v" else "range"
    assert reason_of(CODECS[kind].decode, pack(m)) == expected


@pytest.mark.parametrize(
    ("kind", "key", "value"),
    [
        ("state", "success_rate", 1.0001),
        ("state", "success_rate", -0.1),
        ("health", "success_rate", 2.0),
        ("health", "success_rate_min", -1e-9),
        ("health", "success_rate_min_recent", 1.5),
        ("state", "contact_force_N", -1.0),
        ("state", "time_s", -0.001),
        ("state", "mode", "dancing"),
        ("health", "mode", "IDLE"),
        ("state", "robot_id", ""),
        ("command", "controller_id", ""),
        ("telemetry", "controller", "lqr"),
        ("control", "verb", "explode"),
        ("control", "sender_id", ""),
        ("control_reply", "verb", "explode"),
        ("meta", "robot_id", "a/b"),
        ("meta", "robot_id", ""),
        ("meta", "period_ns", 0),
        ("meta", "dof", 0),
        (
            "health",
            "rtt_us",
            {"count": 1, "p50": -1.0, "p90": 0.0, "p99": 0.0, "p999": 0.0, "max": 0.0},
        ),
    ],
)
def test_out_of_range_values(kind: str, key: str, value: object) -> None:
    m = valid_map(kind)
    m[key] = value
    assert reason_of(CODECS[kind].decode, pack(m)) == "range"


@pytest.mark.parametrize(
    ("verb", "arg", "reason"),
    [
        ("switch_controller", "rabic", None),
        ("switch_controller", "pd", None),
        ("switch_controller", "", "range"),
        ("switch_controller", "lqr", "range"),
        ("estop", "", None),
        ("estop", "now", "range"),
        ("claim", "", None),
    ],
)
def test_control_verb_arguments(verb: str, arg: str, reason: str | None) -> None:
    m = valid_map("control")
    m["verb"] = verb
    m["arg"] = arg
    assert reason_of(codec.decode_control, pack(m)) == reason
