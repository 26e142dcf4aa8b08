"""The log tools refuse a decompression bomb before inflating it (issue 26, item 8).

Before: a 32 KB MCAP whose one zstd chunk inflates to 1 GiB hung ``info``, ``replay``,
``export``, ``plot`` and ``report`` (killed at 60 s, 1.07 GiB resident): mcap's reader
inflates a chunk in one call to the size its frame claims.
"""

import io
import os
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import pytest
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer
from rover_driver.app.log_report import summarise
from rover_driver.cli import main
from rover_driver.errors import RecordingError, RecordTooLargeError
from rover_driver.recording.bounded import inflated, records
from rover_driver.recording.reader import read_log

GIB = 1 << 30
MIB = 1 << 20


def _genuine_log(chunk_bytes: int, compression: CompressionType = CompressionType.ZSTD) -> bytes:
    """A log written by mcap's own writer: 40 messages of 100 KB in chunks of about
    ``chunk_bytes``."""
    out = io.BytesIO()
    writer = Writer(out, compression=compression, chunk_size=chunk_bytes)
    writer.start()
    schema = writer.register_schema("blob", "jsonschema", b"{}")
    channel = writer.register_channel("/blob", "json", schema)
    for i in range(40):
        writer.add_message(channel, i, bytes([i]) * 100_000, i)
    writer.finish()
    return out.getvalue()


@pytest.mark.parametrize(
    ("compression", "claimed"),
    [("zstd", None), ("zstd", 1000), ("lz4", None), ("lz4", 1000)],
    ids=["zstd", "zstd claiming 1000 bytes", "lz4", "lz4 claiming 1000 bytes"],
)
def test_a_chunk_that_inflates_beyond_the_bound_is_refused(mcap_bomb, compression, claimed) -> None:
    # a chunk that says 1 GiB is refused on its word; one that lies is inflated only to
    # one byte past the bound (64 MiB) and refused then: Python's allocations (the codecs'
    # output buffers are bytes objects) peak near the bound, never near the 1 GiB
    data = mcap_bomb(compression, GIB, claimed)
    tracemalloc.start()
    try:
        with pytest.raises(RecordTooLargeError, match="more than the reader's bound of 64 MiB"):
            list(records(io.BytesIO(data)))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 3 * 64 * MIB


def test_a_chunk_of_exactly_the_bound_is_read() -> None:
    # one chunk holding one 1 MiB message: a bound of its inflated size to the byte reads
    # it, one byte less refuses it
    out = io.BytesIO()
    writer = Writer(out, compression=CompressionType.ZSTD, chunk_size=1 << 40)
    writer.start()
    schema = writer.register_schema("blob", "jsonschema", b"{}")
    channel = writer.register_channel("/blob", "json", schema)
    writer.add_message(channel, 1, bytes(MIB), 1)
    writer.finish()
    data = out.getvalue()
    stored = StreamReader(io.BytesIO(data), emit_chunks=True).records
    exact = next(r for r in stored if isinstance(r, Chunk)).uncompressed_size
    assert len([r for r in records(io.BytesIO(data), exact) if isinstance(r, Message)]) == 1
    with pytest.raises(RecordTooLargeError):
        list(records(io.BytesIO(data), exact - 1))


def test_a_chunk_in_a_compression_mcap_does_not_define_is_a_recording_error() -> None:
    chunk = Chunk(
        compression="brotli",
        data=b"x",
        message_start_time=0,
        message_end_time=0,
        uncompressed_crc=0,
        uncompressed_size=1,
    )
    with pytest.raises(RecordingError, match="compressed with 'brotli', which MCAP does not"):
        inflated(chunk, MIB)


def test_a_record_longer_than_the_bound_on_disk_is_refused() -> None:
    data = _genuine_log(4 * MIB, CompressionType.NONE)  # 4 MiB uncompressed chunks
    with pytest.raises(RecordTooLargeError, match="exceeds limit 1048576"):
        list(records(io.BytesIO(data), max_record_bytes=MIB))


def test_within_the_bound_the_records_are_mcaps_own() -> None:
    # the records equal those of mcap's stream reader on a log mcap's writer wrote, in
    # both codecs, with chunks just under the bound; one byte less and the log is refused
    for compression in (CompressionType.ZSTD, CompressionType.LZ4, CompressionType.NONE):
        data = _genuine_log(2 * MIB, compression)
        theirs = [r for r in StreamReader(io.BytesIO(data)).records if isinstance(r, Message)]
        ours = [r for r in records(io.BytesIO(data), 3 * MIB) if isinstance(r, Message)]
        assert len(ours) == 40
        assert [(m.log_time, m.data) for m in ours] == [(m.log_time, m.data) for m in theirs]
        with pytest.raises(RecordTooLargeError):
            list(records(io.BytesIO(data), 2 * MIB))
        assert all(isinstance(m.data, bytes) for m in ours)


@pytest.fixture(scope="module", params=[None, 1000], ids=["claims 1 GiB", "claims 1000 bytes"])
def bomb_path(tmp_path_factory, mcap_bomb, request) -> Path:
    """The red team's file: 32 KB, one zstd chunk that inflates to 1 GiB."""
    path = tmp_path_factory.mktemp("bomb") / "bomb.mcap"
    path.write_bytes(mcap_bomb("zstd", GIB, request.param))
    assert path.stat().st_size < 40_000
    return path


@pytest.mark.parametrize(
    "tool",
    [
        ["info"],
        ["plot", "-o", "TMP/plot.png"],
        ["replay"],
        ["replay", "--to-bus", "--connect", "udpout:127.0.0.1:9"],
        ["replay", "--live", "127.0.0.1:0"],
        ["export", "--can", "TMP/frames.asc"],
    ],
    ids=lambda argv: " ".join(argv[:2]),
)
def test_every_log_tool_refuses_the_bomb_in_one_line(bomb_path, tool, capsys, tmp_path) -> None:
    argv = [tool[0], str(bomb_path), *[a.replace("TMP", str(tmp_path)) for a in tool[1:]]]
    assert main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err
    assert err.startswith(f"error: {bomb_path}: a chunk ")
    assert "more than the reader's bound of 64 MiB (--max-record-mib" in err


def test_report_gives_the_bomb_a_row_with_its_error(bomb_path) -> None:
    row = summarise(str(bomb_path))
    assert "more than the reader's bound of 64 MiB" in row["error"]
    assert row["rms_error_m"] == ""


def test_max_record_mib_reads_a_genuine_log_with_big_chunks(tmp_path, capsys) -> None:
    path = tmp_path / "big-chunks.mcap"
    path.write_bytes(_genuine_log(2 * MIB))
    assert main(["info", str(path), "--max-record-mib", "1"]) == 1
    assert "bound of 1 MiB" in capsys.readouterr().err
    assert main(["info", str(path), "--json"]) == 0
    assert '"/blob": 40' in capsys.readouterr().out
    assert read_log(path).counts["/blob"] == 40
    assert main(["info", str(path), "--max-record-mib", "0"]) == 2
    assert "--max-record-mib 0: must be > 0" in capsys.readouterr().err


def test_info_on_the_bomb_ends_at_once_in_little_memory(bomb_path) -> None:
    # a process of its own, its peak resident memory from the kernel (wait4's rusage);
    # before: the bomb claiming its true size ran 60 s (killed) and reached 1.07 GB
    child = subprocess.Popen(
        [sys.executable, "-m", "rover_driver", "info", str(bomb_path)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 60.0
    while True:  # bounded: a hang is killed and fails the test
        pid, status, usage = os.wait4(child.pid, os.WNOHANG)
        if pid:
            child.returncode = os.waitstatus_to_exitcode(status)
            break
        if time.monotonic() > deadline:
            child.kill()
            child.wait()
            pytest.fail("info on the bomb still ran after 60 s")
        time.sleep(0.02)
    err = child.stderr.read().decode() if child.stderr else ""
    assert child.returncode == 1, err
    assert "bound of 64 MiB" in err
    assert usage.ru_maxrss * 1024 < 400 * MIB  # the process, with its imports: not 1 GiB
