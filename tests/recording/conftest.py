"""The recording tests' fixtures. ``mcap_bomb``: hostile MCAP files for the reader,
written with mcap's own record encoders: a chunk of a few KB that inflates to
``inflated_bytes`` (zstd or lz4), claiming its true size or a small lie in
``uncompressed_size``. Built in pieces, so making a 1 GiB bomb never holds 1 GiB."""

from __future__ import annotations

import lz4.frame
import pytest
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.records import Chunk, DataEnd, Footer, Header
from mcap.writer import MCAP0_MAGIC

PIECE = 1 << 20


def compressed_zeros(compression: str, inflated_bytes: int) -> bytes:
    """``inflated_bytes`` zero bytes compressed, one MiB at a time."""
    zeros = bytes(PIECE)
    pieces, rest = divmod(inflated_bytes, PIECE)
    if compression == "zstd":
        zstd = zstandard.ZstdCompressor().compressobj()
        out = [zstd.compress(zeros) for _ in range(pieces)]
        return b"".join([*out, zstd.compress(bytes(rest)), zstd.flush()])
    lz4_stream = lz4.frame.LZ4FrameCompressor()
    out = [lz4_stream.begin()] + [lz4_stream.compress(zeros) for _ in range(pieces)]
    return b"".join([*out, lz4_stream.compress(bytes(rest)), lz4_stream.flush()])


def bomb(compression: str, inflated_bytes: int, claimed_bytes: int | None = None) -> bytes:
    """A complete MCAP file (header, one chunk, data end, footer) whose chunk inflates to
    ``inflated_bytes`` and claims ``claimed_bytes`` (default: the truth)."""
    builder = RecordBuilder()
    Header(profile="", library="a red team").write(builder)
    Chunk(
        compression=compression,
        data=compressed_zeros(compression, inflated_bytes),
        message_start_time=0,
        message_end_time=0,
        uncompressed_crc=0,
        uncompressed_size=inflated_bytes if claimed_bytes is None else claimed_bytes,
    ).write(builder)
    DataEnd(data_section_crc=0).write(builder)
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(builder)
    body = builder.end()
    return MCAP0_MAGIC + body + MCAP0_MAGIC


@pytest.fixture(scope="session")
def mcap_bomb():
    """:func:`bomb`, for the tests."""
    return bomb
