"""An MCAP file's records with no record or chunk bigger than a bound: a decompression bomb
(32 KB on disk that a zstd chunk inflates to 1 GiB) is refused before it is inflated.

mcap's :class:`~mcap.stream_reader.StreamReader` bounds the length of a record on disk
(``record_size_limit``) but inflates a chunk in one call to whatever size its frame
claims. Here the stream reader hands the chunks over unopened (``emit_chunks=True``) and
each is inflated by its own library's *streaming* decompressor told to stop one byte past
the bound (``zstandard``'s ``stream_reader(...).read(n)``, ``lz4.frame``'s
``decompress(data, max_length=n)``), so neither a chunk's ``uncompressed_size`` nor its
frame header can make the reader allocate more than the bound. The inflated chunk is then
split into records by mcap's own :func:`~mcap.stream_reader.breakup_chunk`.

The bound is ``--max-record-mib`` of every log tool (``info``, ``plot``, ``replay``,
``export``, ``report``); its default, :data:`~rover_driver.recording.params.
DEFAULT_MAX_RECORD_BYTES` (64 MiB), is far above what the recorder writes (1 MiB chunks)
and far below a companion computer's memory.
"""

from __future__ import annotations

import dataclasses
import io
from collections.abc import Iterator
from typing import IO

from mcap.exceptions import RecordLengthLimitExceeded
from mcap.records import Chunk, McapRecord
from mcap.stream_reader import StreamReader, breakup_chunk

from rover_driver.errors import RecordingError, RecordTooLargeError
from rover_driver.recording.params import DEFAULT_MAX_RECORD_BYTES

MIB = 2**20
#: what every refusal ends with: the way out for a genuine log
_RAISE_IT = "(--max-record-mib: raise it if the log is genuine)"


def records(
    stream: IO[bytes], max_record_bytes: int = DEFAULT_MAX_RECORD_BYTES
) -> Iterator[McapRecord]:
    """The records of the MCAP ``stream`` in file order, chunks opened; raises
    :class:`~rover_driver.errors.RecordTooLargeError` at the first record or chunk beyond
    ``max_record_bytes`` (mcap's own errors pass through: the caller decides what a corrupt
    file means)."""
    reader = StreamReader(
        stream, skip_magic=False, emit_chunks=True, record_size_limit=max_record_bytes
    )
    stored = iter(reader.records)
    while True:
        try:
            record = next(stored)
        except StopIteration:
            return
        except RecordLengthLimitExceeded as exc:  # a record longer than the bound on disk
            raise RecordTooLargeError(f"{exc} {_RAISE_IT}") from exc
        if isinstance(record, Chunk):
            yield from breakup_chunk(inflated(record, max_record_bytes))
        else:
            yield record


def inflated(chunk: Chunk, max_record_bytes: int) -> Chunk:
    """``chunk`` with its data decompressed (compression ""), never more than the bound."""
    if chunk.uncompressed_size > max_record_bytes:
        raise RecordTooLargeError(
            _too_large(f"a chunk claims {chunk.uncompressed_size} bytes,", max_record_bytes)
        )
    data = _decompress(chunk, max_record_bytes + 1)
    if len(data) > max_record_bytes:
        raise RecordTooLargeError(_too_large("a chunk inflates to", max_record_bytes))
    return dataclasses.replace(chunk, compression="", data=data)


def _decompress(chunk: Chunk, at_most: int) -> bytes:
    if chunk.compression == "zstd":
        import zstandard  # noqa: PLC0415 - mcap's own dependency, as mcap imports it

        reader = zstandard.ZstdDecompressor().stream_reader(
            io.BytesIO(chunk.data), read_across_frames=True
        )
        return bytes(reader.read(at_most))
    if chunk.compression == "lz4":
        import lz4.frame  # noqa: PLC0415

        return bytes(lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=at_most))
    if chunk.compression == "":
        return bytes(chunk.data)
    raise RecordingError(
        f"a chunk is compressed with {chunk.compression!r}, which MCAP does not define"
    )


def _too_large(what: str, bound: int) -> str:
    return f"{what} more than the reader's bound of {bound / MIB:g} MiB {_RAISE_IT}"
