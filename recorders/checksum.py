"""CRC-32 with zlib's polynomial, the checksum MCAP's chunks, data section and summary carry.

Why not ``zlib.crc32`` alone: ISA-L's (python-isal; carry-less multiplication) runs at about
11 GB/s on this machine against zlib's 2-4 GB/s, and the data section's check is on the
critical path of every ``load()`` (the first batch is judged by it): 45 MB in 3 ms against
12-19 ms on the benchmark log. The writer's chunk and data-section CRCs are on the recording
path. Both functions release the GIL and give the same values; zlib's is the fallback where
python-isal has no wheel (pyproject installs it only where it has one).
"""

from __future__ import annotations

try:
    from isal.isal_zlib import crc32
except ImportError:  # pragma: no cover - a platform without python-isal's wheel
    from zlib import crc32

__all__ = ["crc32"]
