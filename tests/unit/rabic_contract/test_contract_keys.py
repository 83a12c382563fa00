"""Key expressions come from one module and robot ids are validated."""

from __future__ import annotations

import pytest
import zenoh
from hypothesis import given
from hypothesis import strategies as st

from rabic_contract import keys
from rabic_contract.errors import ParameterError


def test_robot_keys() -> None:
    k = keys.RobotKeys.for_robot("fr3")
    assert k.state == "rabic/fr3/state"
    assert k.command == "rabic/fr3/command"
    assert k.telemetry == "rabic/fr3/telemetry"
    assert k.health == "rabic/fr3/health"
    assert k.meta == "rabic/fr3/meta"
    assert k.control == "rabic/fr3/control"
    assert k.alive == "rabic/fr3/alive"
    assert keys.robot_key("wmm-1", keys.STATE) == "rabic/wmm-1/state"


def test_discovery_wildcards_match_robot_keys() -> None:
    k = keys.RobotKeys.for_robot("wmm-1")
    assert zenoh.KeyExpr(keys.ALL_META).intersects(zenoh.KeyExpr(k.meta))
    assert zenoh.KeyExpr(keys.ALL_ALIVE).intersects(zenoh.KeyExpr(k.alive))
    assert zenoh.KeyExpr(keys.ALL_HEALTH).intersects(zenoh.KeyExpr(k.health))
    assert not zenoh.KeyExpr(keys.ALL_META).intersects(zenoh.KeyExpr(k.state))
    assert zenoh.KeyExpr(keys.ALL_KEYS).includes(zenoh.KeyExpr(k.command))


@pytest.mark.parametrize(
    "bad", ["", "a/b", "fr3*", "$x", "a?b", "a#b", "fr 3", "fr3\n", "tab\there", "@admin", "\x00"]
)
def test_invalid_robot_ids_are_rejected_with_a_clear_error(bad: str) -> None:
    with pytest.raises(ParameterError, match="robot_id") as info:
        keys.validate_robot_id(bad)
    assert "allowed" in str(info.value)
    with pytest.raises(ParameterError):
        keys.RobotKeys.for_robot(bad)
    with pytest.raises(ParameterError):
        keys.robot_key(bad, keys.STATE)


def test_non_str_robot_id_is_rejected() -> None:
    with pytest.raises(ParameterError):
        keys.validate_robot_id(7)  # type: ignore[arg-type]


def test_unknown_suffix_is_rejected() -> None:
    with pytest.raises(ParameterError, match="suffix"):
        keys.robot_key("fr3", "status")


@given(st.text(min_size=1, max_size=24))
def test_every_accepted_id_makes_valid_zenoh_keys(robot_id: str) -> None:
    try:
        keys.validate_robot_id(robot_id)
    except ParameterError:
        return
    k = keys.RobotKeys.for_robot(robot_id)
    for key in (k.state, k.command, k.telemetry, k.health, k.meta, k.control, k.alive):
        assert str(zenoh.KeyExpr(key)) == key  # valid and already canonical
    assert keys.robot_id_from_key(k.meta) == robot_id


def test_robot_id_from_key() -> None:
    assert keys.robot_id_from_key("rabic/fr3/alive") == "fr3"
    for bad in (
        "rabic/fr3",
        "other/fr3/state",
        "rabic/fr3/nope",
        "rabic/a/b/state",
        "rabic/*/meta",
    ):
        with pytest.raises(ParameterError):
            keys.robot_id_from_key(bad)


def test_robot_keys_validate_when_built_directly() -> None:
    with pytest.raises(ParameterError):
        keys.RobotKeys("a/b", "", "", "", "", "", "", "", "")
