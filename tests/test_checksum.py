"""The log's CRC-32 (``recorders.checksum``, ISA-L's where it is installed) is zlib's."""

from __future__ import annotations

import zlib

from hypothesis import given
from hypothesis import strategies as st

from recorders.checksum import crc32


@given(st.binary(max_size=5000), st.integers(0, 2**32 - 1), st.integers(0, 5000))
def test_crc32_is_zlibs_whole_and_in_parts(data: bytes, start: int, cut: int) -> None:
    assert crc32(data) == zlib.crc32(data)
    assert crc32(data, start) == zlib.crc32(data, start)
    cut = min(cut, len(data))
    assert crc32(memoryview(data)[cut:], crc32(data[:cut])) == zlib.crc32(data)
