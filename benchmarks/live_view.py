"""The live view's cost to the loop: the lock-step stack (service, CAN link, simulated
rover on virtual CAN, recording on), 100 Hz, with the live view off, on without a client,
with a client that reads everything, and with a client that subscribes to every topic and
then stops reading (its socket stays open: the server's per-client backlog fills and drops);
× real time, and the real-time 1 kHz loop's overruns with the stuck client.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import sys
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

from rover_driver.app.config import load_config
from rover_driver.app.stack import build_stack
from rover_driver.recording.live import LiveView
from websockets.sync.client import connect

from benchmarks.common import Row, report

NAME = "live_view"
#: the stuck client stops reading once subscribed to this many channels (pose, tf,
#: reference, control, log, health, path, can rx/tx: a run's first second has them)
STUCK_AFTER_CHANNELS = 6
_channels = itertools.count()


@contextlib.contextmanager
def _client(port: int, *, reads: bool) -> Iterator[None]:
    """A Foxglove WebSocket client that subscribes to every channel it is told of; with
    ``reads = False`` it stops reading after subscribing."""
    stop = threading.Event()
    subscribed_to: list[dict[str, int]] = []

    def run() -> None:
        url = f"ws://127.0.0.1:{port}"
        with connect(url, subprotocols=["foxglove.sdk.v1"], close_timeout=0.5) as ws:
            next_id = itertools.count(1)
            while not stop.is_set():
                try:
                    frame = ws.recv(timeout=0.05)
                except TimeoutError:
                    continue
                except Exception:
                    return
                if isinstance(frame, str) and json.loads(frame)["op"] == "advertise":
                    channels = json.loads(frame)["channels"]
                    subscriptions = [{"id": next(next_id), "channelId": c["id"]} for c in channels]
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
                    subscribed_to.extend(subscriptions)
                if not reads and len(subscribed_to) >= STUCK_AFTER_CHANNELS:
                    stop.wait()  # subscribed to the run's topics; never reads again
                    return

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(5)


def _run(directory: Path, *, live: str, clock: str, rate_hz: float, duration_s: float) -> dict:
    config = load_config(
        None,
        [
            "simulator.in_process=true",
            f"service.clock={clock}",
            f"service.rate_hz={rate_hz:g}",
            f"trajectory.duration_s={duration_s:g}",
            f'link.can.channel="live-bench-{next(_channels)}"',
            f'recording.directory="{directory}"',
            "service.pose_timeout_s=0.5",
        ],
    )
    view = None if live == "off" else LiveView("127.0.0.1", 0)
    with contextlib.ExitStack() as stack:
        if view is not None and live != "no client":
            stack.enter_context(_client(view.port, reads=live == "reading client"))
        with build_stack(config, live=view) as built:
            result = built.service.run()
    stats = result.stats
    return {
        "speed": stats.speed_vs_wall_clock,
        "overruns": stats.overruns,
        "periods": stats.periods,
    }


def run(quick: bool = False) -> list[Row]:
    """Each case run ``repeats`` times, interleaved, the best kept (this VM is noisy)."""
    duration_s, repeats = (1.0, 1) if quick else (20.0, 3)
    lockstep_cases = ("off", "no client", "reading client", "stuck client")
    best: dict[str, float] = {}
    rows: list[Row] = []
    with tempfile.TemporaryDirectory() as scratch:
        directory = Path(scratch)
        for _ in range(repeats):
            for live in lockstep_cases:
                speed = _run(
                    directory, live=live, clock="lockstep", rate_hz=100, duration_s=duration_s
                )["speed"]
                best[live] = max(best.get(live, 0.0), speed)
        for live in lockstep_cases:
            rows.append(
                Row(NAME, f"lock-step, 100 Hz, live view {live}", best[live], "× real time")
            )
        for live in ("off", "stuck client"):
            result = _run(
                directory,
                live=live,
                clock="realtime",
                rate_hz=1000,
                duration_s=0.5 if quick else 5.0,
            )
            rows.append(
                Row(
                    NAME,
                    f"real time, 1 kHz, live view {live}: overruns",
                    result["overruns"],
                    f"of {result['periods']:.0f}",
                )
            )
    return rows


if __name__ == "__main__":
    report(run(quick="--quick" in sys.argv[1:]), NAME)
