"""The recorder's packed chunk indexes: the same MCAP file byte for byte, in a fraction of
the memory mcap's own list holds until the summary."""

from __future__ import annotations

import io
import tracemalloc

from mcap.reader import make_reader
from mcap.records import ChunkIndex
from mcap.writer import CompressionType, Writer

from rabic_recorder.recorder import PackedChunkIndexes, pack_chunk_indexes


def _write(packed: bool) -> tuple[bytes, Writer]:
    out = io.BytesIO()
    w = Writer(out, chunk_size=4096, compression=CompressionType.ZSTD)
    if packed:
        assert pack_chunk_indexes(w)  # fails if an mcap upgrade moved the list: look again
    w.start(profile="", library="test")
    channels = [w.register_channel(topic=f"/t{i}", message_encoding="json", schema_id=0) for i in range(24)]
    for n in range(3000):
        ch = channels[n % 7 if n % 50 else 23]  # chunks with different channel sets
        data = b'{"n": %d}' % n
        w.add_message(channel_id=ch, log_time=10**18 + n * 1000, publish_time=n, data=data, sequence=n)
    w.finish()
    return out.getvalue(), w


def test_the_file_is_byte_for_byte_what_mcap_writes() -> None:
    plain, _ = _write(packed=False)
    packed, w = _write(packed=True)
    assert packed == plain
    summary = make_reader(io.BytesIO(packed)).get_summary()
    assert summary is not None and len(summary.chunk_indexes) > 20
    assert len(w._Writer__chunk_indices) == len(summary.chunk_indexes)  # type: ignore[attr-defined]


def test_a_packed_index_is_a_fraction_of_a_chunk_index() -> None:
    def index(i: int) -> ChunkIndex:
        return ChunkIndex(
            message_start_time=10**18 + i,
            message_end_time=10**18 + i + 999_000_000,
            chunk_start_offset=10**9 + i,
            chunk_length=500_000 + i,
            message_index_offsets={c: 10**9 + 7 * i + c for c in range(1, 25)},
            message_index_length=20_000 + i,
            compression="zstd",
            compressed_size=300_000 + i,
            uncompressed_size=900_000 + i,
        )

    tracemalloc.start()
    try:
        before = tracemalloc.take_snapshot()
        packed = PackedChunkIndexes()
        for i in range(1800):  # a 30-minute recording's chunks
            packed.append(index(i))
        size = sum(d.size_diff for d in tracemalloc.take_snapshot().compare_to(before, "filename"))
    finally:
        tracemalloc.stop()
    assert size < 1800 * 500, size  # ~0.3 kB each (a ChunkIndex: ~2.3 kB)
    assert list(packed) == [index(i) for i in range(1800)]
