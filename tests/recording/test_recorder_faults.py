"""A recorder that cannot write does not stop the rover: the run goes on and says so."""

import itertools
import os
import time
from pathlib import Path

import pytest
from rover_driver.app.config import load_config
from rover_driver.app.stack import build_stack
from rover_driver.recording.params import RecordingParams
from rover_driver.recording.recorder import McapRecorder
from rover_driver.service import ExitReason, Status

_channels = itertools.count()


def _config(*extra: str):
    return load_config(
        None,
        [
            "simulator.in_process=true",
            "service.clock=lockstep",
            "service.rate_hz=50",
            "trajectory.duration_s=3",
            f'link.can.channel="recorder-faults-{next(_channels)}"',
            *extra,
        ],
    )


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write into a read-only directory")
def test_an_unwritable_log_directory_runs_without_recording(tmp_path: Path) -> None:
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    _check_runs_without_log(_config(f'recording.directory="{locked}"'))


def test_a_log_directory_that_is_a_file_runs_without_recording(tmp_path: Path) -> None:
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("")
    _check_runs_without_log(_config(f'recording.directory="{blocker}"'))


def _check_runs_without_log(config) -> None:
    statuses: list[Status] = []
    with build_stack(config, on_status=statuses.append) as stack:
        result = stack.service.run()
    assert stack.log_path is None
    assert result.reason is ExitReason.FINISHED and result.tracking.samples == 150
    assert statuses and all("RECORDING: off (" in s.line() for s in statuses)


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full to fill the disk")
def test_a_full_disk_mid_run_is_reported_and_the_run_goes_on() -> None:
    config = _config("trajectory.duration_s=4")
    statuses: list[Status] = []
    # every write to /dev/full fails with ENOSPC: the first chunk flush (10 ms) hits it
    recorder = McapRecorder(
        Path("/dev/full"), RecordingParams(flush_interval_s=0.01), clock=time.monotonic
    )
    with build_stack(config, on_status=statuses.append, recorder=recorder) as stack:
        stack.service.status_interval_s = 0.5
        result = stack.service.run()
    assert result.reason is ExitReason.FINISHED and result.tracking.samples == 200
    assert "No space left on device" in recorder.error
    assert any("RECORDING:" in s.line() and "No space left" in s.line() for s in statuses)


def test_any_failure_of_the_writer_thread_is_reported_and_the_run_goes_on(
    tmp_path: Path, monkeypatch
) -> None:
    # mcap 1.4 had no Writer.flush(): the thread died with AttributeError and nobody knew
    config = _config("trajectory.duration_s=3")
    recorder = McapRecorder(
        tmp_path / "run.mcap", RecordingParams(flush_interval_s=0.01), clock=time.monotonic
    )

    def missing_flush() -> None:
        raise AttributeError("'Writer' object has no attribute 'flush'")

    monkeypatch.setattr(recorder._file._writer, "flush", missing_flush)  # the mcap Writer
    statuses: list[Status] = []
    with build_stack(config, on_status=statuses.append, recorder=recorder) as stack:
        stack.service.status_interval_s = 0.5
        result = stack.service.run()
    assert result.reason is ExitReason.FINISHED and result.tracking.samples == 150
    assert "AttributeError: 'Writer' object has no attribute 'flush'" in recorder.error
    assert any("RECORDING: " in status.line() for status in statuses[1:])
