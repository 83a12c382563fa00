"""The recorder's process settings."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import pytest

# A block that glibc maps is freed, so glibc raises its threshold above its size; 20 more
# such blocks, each with a small block allocated above it before it is freed, as the
# recorder's chunks are. Prints the RSS they keep after being freed [MB].
_CHURN = textwrap.dedent(
    """
    import sys
    from rabic_recorder.recorder import return_large_blocks

    def rss_kb():
        with open("/proc/self/status") as fh:
            return next(int(line.split()[1]) for line in fh if line.startswith("VmRSS"))

    if sys.argv[1] == "fixed":
        assert return_large_blocks(), "mallopt refused"
    n = 4 << 20
    block = b"x" * n
    del block
    base = rss_kb()
    small = []
    for _ in range(20):
        block = b"y" * n
        small.append(b"z" * 1000)
        del block
    print((rss_kb() - base) / 1024)
    """
)


def _kept_mb(mode: str) -> float:
    out = subprocess.run(
        [sys.executable, "-c", _CHURN, mode], capture_output=True, text=True, check=True, timeout=60
    )
    return float(out.stdout.strip())


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's allocator")
def test_large_blocks_are_given_back_once_the_threshold_is_fixed() -> None:
    # the default: the freed 4 MiB blocks stay in the heap, under the small ones
    assert _kept_mb("default") >= 3.0
    assert _kept_mb("fixed") < 1.0


def test_the_recording_file_is_written_in_short_pieces(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """No write() system call copies more than WRITE_PIECE_BYTES (a real-time thread on the
    writer's CPU waits for the copy on a kernel that does not preempt), and nothing is lost."""
    from rabic_recorder.recorder import WRITE_PIECE_BYTES, open_for_recording

    sizes: list[int] = []
    real_write = os.write

    def spy(fd: int, data: Any) -> int:
        sizes.append(len(memoryview(data).cast("B")))
        return real_write(fd, data)

    monkeypatch.setattr(os, "write", spy)
    payload = bytes(range(256)) * (5 * WRITE_PIECE_BYTES // 256) + b"tail"
    path = tmp_path / "pieces.bin"
    with open_for_recording(path) as fh:
        fh.write(b"head")  # buffered, then flushed in front of the large write
        fh.write(payload)
        assert fh.tell() == 4 + len(payload)
    monkeypatch.undo()
    assert path.read_bytes() == b"head" + payload
    assert sizes and max(sizes) <= WRITE_PIECE_BYTES and sum(sizes) == 4 + len(payload), sizes
