"""Both MCAP writers (`[recording] writer`: the mcap library, foxglove-sdk) write logs
that the project's reader and the mcap library read back the same."""

import itertools
from pathlib import Path

import pytest
from mcap.reader import make_reader
from rover_driver.app.config import load_config
from rover_driver.app.stack import build_stack
from rover_driver.recording import topics
from rover_driver.recording.reader import read_log

_channels = itertools.count()


def _record(directory: Path, writer: str) -> Path:
    config = load_config(
        None,
        [
            "simulator.in_process=true",
            f'link.can.channel="writers-{next(_channels)}"',
            "service.clock=lockstep",
            "service.rate_hz=50",
            "trajectory.duration_s=2",
            f'recording.directory="{directory}"',
            f'recording.writer="{writer}"',
        ],
    )
    with build_stack(config) as stack:
        stack.service.run()
    assert stack.log_path is not None
    return stack.log_path


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    return {
        writer: _record(tmp_path_factory.mktemp(writer), writer)
        for writer in ("mcap", "foxglove-sdk")
    }


def test_both_writers_record_the_same_topics_schemas_and_rows(logs) -> None:
    library, sdk = (read_log(logs[w], wire=True) for w in ("mcap", "foxglove-sdk"))
    assert sdk.closed_cleanly and not sdk.problem
    assert sdk.schemas == library.schemas
    assert sdk.schemas[topics.POSE] == "foxglove.PoseInFrame"
    assert sdk.counts == library.counts
    assert [row.x for row in sdk.control] == [row.x for row in library.control]
    assert sdk.metadata[topics.METADATA_START] == library.metadata[topics.METADATA_START]
    assert sdk.config()["trajectory"] == library.config()["trajectory"]
    assert sdk.config()["recording"]["writer"] == "foxglove-sdk"


def test_the_sdk_writers_file_reads_with_the_mcap_library(logs) -> None:
    with logs["foxglove-sdk"].open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        messages = list(reader.iter_messages(topics=[topics.CONTROL]))
    assert summary is not None and summary.statistics.message_count > 400
    assert (
        len(messages)
        == summary.statistics.channel_message_counts[
            next(i for i, c in summary.channels.items() if c.topic == topics.CONTROL)
        ]
    )
