"""docs/protocol.md stays true: its example bytes decode, and it names every field."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from contract_samples import KINDS, valid_map

from rabic_contract import codec, keys, messages

DOC = Path(__file__).resolve().parents[3] / "docs" / "protocol.md"


def doc_text() -> str:
    return DOC.read_text(encoding="utf-8")


def test_example_command_bytes_decode_as_described() -> None:
    block = re.search(r"<!-- example-command-hex -->\s*```text\n(.*?)```", doc_text(), flags=re.DOTALL)
    assert block is not None
    data = bytes.fromhex(block.group(1))
    assert len(data) == 137
    msg = codec.decode_command(data, 7)
    assert msg.controller_id == "ctl-1"
    assert msg.seq == 42
    assert msg.t_send_ns == 123456789000
    assert msg.state_seq == 41
    np.testing.assert_array_equal(msg.tau_Nm, [1.5, -2.0, 0, 0, 0, 0, 0.25])
    assert codec.encode_command(msg) == data  # the generic encoder is the minimal encoding


@pytest.mark.parametrize("kind", KINDS)
def test_doc_names_every_field(kind: str) -> None:
    text = doc_text()
    assert f"### `{kind}`" in text
    for key in valid_map(kind):
        assert f"`{key}`" in text, (kind, key)


def test_doc_lists_keys_verbs_modes_and_reasons() -> None:
    text = doc_text()
    for suffix in keys.SUFFIXES:
        assert f"`rabic/{{robot}}/{suffix}`" in text
    for word in (
        *messages.VERBS,
        *codec.REJECT_REASONS,
        messages.REJECT_LEASE,
        messages.REJECT_FUTURE,
    ):
        assert f"`{word}`" in text, word
    for reply in (
        messages.REPLY_LEASE_HELD,
        messages.REPLY_NOT_HOLDER,
        messages.REPLY_NOT_IN_REFLEX,
    ):
        assert f"`{reply}`" in text, reply
    assert messages.REFLEX_COMMUNICATION in text
    assert str(messages.CONSECUTIVE_MISS_LIMIT) + " consecutive misses" in text
