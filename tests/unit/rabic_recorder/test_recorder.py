"""The recorder's process settings."""

from __future__ import annotations

import subprocess
import sys
import textwrap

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
