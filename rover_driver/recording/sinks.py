"""Where the recorder's messages go: an MCAP file written by one of two writers.

Both take the same already-encoded messages (topic, schema = (name, encoding, data),
message encoding, payload, log time) from the recorder's thread:

* :class:`McapLibraryFile` — the ``mcap`` package's ``Writer`` (pure Python): one schema
  record per distinct schema, one channel per topic, per-channel sequence numbers, chunks
  closed by :meth:`flush`;
* :class:`FoxgloveSdkFile` — foxglove-sdk's ``MCAPWriter`` (Rust): a channel per topic in
  the writer's own ``Context``, ``Channel.log`` per message, :meth:`flush` likewise.

``[recording] writer`` picks one; docs/logs.md has the comparison.
"""

from __future__ import annotations

from pathlib import Path
from typing import IO, Any, Protocol

from rover_driver.errors import RecordingError
from rover_driver.extras import need

__all__ = ["WRITERS", "FileSink", "FoxgloveSdkFile", "McapLibraryFile", "open_file_sink"]

Schema = tuple[str, str, bytes]


class FileSink(Protocol):
    def add(
        self, topic: str, schema: Schema, message_encoding: str, payload: bytes, log_ns: int
    ) -> None: ...
    def metadata(self, name: str, values: dict[str, str]) -> None: ...
    def flush(self) -> None: ...
    def finish(self) -> None: ...
    def abandon(self) -> None: ...


class McapLibraryFile:
    def __init__(self, path: Path, compression: str, library: str) -> None:
        from mcap.writer import CompressionType, IndexType, Writer  # noqa: PLC0415

        kinds = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file: IO[bytes] = path.open("wb")
        except OSError as exc:
            raise RecordingError(f"{path}: cannot create the log: {exc}") from exc
        self._writer = Writer(
            self._file,
            compression=kinds.get(compression, CompressionType.NONE),
            # no attachments are written: no (empty) attachment index for readers to trip on
            index_types=IndexType.ALL & ~IndexType.ATTACHMENT,
        )
        self._writer.start(profile="", library=library)
        self._schemas: dict[Schema, int] = {}  # one schema record per distinct schema
        self._channels: dict[str, int] = {}
        self._sequence: dict[int, int] = {}

    def add(
        self, topic: str, schema: Schema, message_encoding: str, payload: bytes, log_ns: int
    ) -> None:
        channel = self._channels.get(topic)
        if channel is None:
            schema_id = self._schemas.get(schema)
            if schema_id is None:
                name, encoding, data = schema
                schema_id = self._schemas[schema] = self._writer.register_schema(
                    name=name, encoding=encoding, data=data
                )
            channel = self._channels[topic] = self._writer.register_channel(
                topic, message_encoding, schema_id
            )
        sequence = self._sequence.get(channel, 0)
        self._sequence[channel] = sequence + 1
        self._writer.add_message(
            channel, log_time=log_ns, data=payload, publish_time=log_ns, sequence=sequence
        )

    def metadata(self, name: str, values: dict[str, str]) -> None:
        self._writer.add_metadata(name, values)

    def flush(self) -> None:
        self._writer.flush()

    def finish(self) -> None:
        self._writer.finish()
        self._file.close()

    def abandon(self) -> None:
        self._file.close()


class FoxgloveSdkFile:
    def __init__(self, path: Path, compression: str, library: str) -> None:
        need("foxglove", "live", '[recording] writer = "foxglove-sdk"')
        import foxglove  # noqa: PLC0415
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions  # noqa: PLC0415

        kinds = {"zstd": MCAPCompression.Zstd, "lz4": MCAPCompression.Lz4}
        self._foxglove = foxglove
        self._context = foxglove.Context()
        options = MCAPWriteOptions(compression=kinds.get(compression), profile="")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = foxglove.open_mcap(
                path, allow_overwrite=True, context=self._context, writer_options=options
            )
        except Exception as exc:  # the SDK's own error types
            raise RecordingError(f"{path}: cannot create the log: {exc}") from exc
        del library  # the SDK writes its own library string
        self._channels: dict[str, Any] = {}

    def add(
        self, topic: str, schema: Schema, message_encoding: str, payload: bytes, log_ns: int
    ) -> None:
        channel = self._channels.get(topic)
        if channel is None:
            name, encoding, data = schema
            channel = self._channels[topic] = self._foxglove.Channel(
                topic,
                schema=self._foxglove.Schema(name=name, encoding=encoding, data=data),
                message_encoding=message_encoding,
                context=self._context,
            )
        channel.log(payload, log_time=log_ns)

    def metadata(self, name: str, values: dict[str, str]) -> None:
        self._writer.write_metadata(name, values)

    def flush(self) -> None:
        self._writer.flush()

    def finish(self) -> None:
        self._writer.close()

    def abandon(self) -> None:
        self._writer.close()


WRITERS: dict[str, type[McapLibraryFile] | type[FoxgloveSdkFile]] = {
    "mcap": McapLibraryFile,
    "foxglove-sdk": FoxgloveSdkFile,
}


def open_file_sink(writer: str, path: Path, compression: str, library: str) -> FileSink:
    """The file sink ``[recording] writer`` names (RecordingError when it cannot open)."""
    return WRITERS[writer](path, compression, library)
