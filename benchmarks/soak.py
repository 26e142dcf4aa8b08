"""The soak test: ``python -m benchmarks.soak [MINUTES]`` (default 30 simulated minutes).

See :mod:`benchmarks.soak_harness` for what runs; prints the report as the benchmarks' table.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
from pathlib import Path

from benchmarks.common import Row, report
from benchmarks.soak_harness import run_soak


def run(minutes: float = 30.0, quick: bool = False) -> list[Row]:
    if quick:
        minutes = 0.25
    with tempfile.TemporaryDirectory() as scratch:
        r = run_soak(minutes, Path(scratch))
    rows = [
        Row("soak", "simulated time", r.simulated_s, "s"),
        Row("soak", "wall-clock time", r.wall_s, "s"),
        Row("soak", "periods (50 Hz)", r.periods, "periods"),
        *(
            Row("soak", f"faults injected: {kind}", count, "faults")
            for kind, count in sorted(r.faults.items())
        ),
        Row("soak", "failsafe entries", r.failsafe_entries, "entries"),
        Row("soak", "crashes (must be 0)", r.crashes, "crashes"),
        Row(
            "soak",
            "setpoints outside the limits (must be 0)",
            r.out_of_limit_setpoints,
            f"of {r.setpoints}",
        ),
        Row("soak", "messages lost from the MCAP log (must be 0)", r.log_messages_lost, "messages"),
    ]
    for name, values in (
        ("last valid pose → stop command", r.time_to_stop_command_s),
        ("last valid pose → zero setpoint", r.time_to_zero_s),
    ):
        if values:
            rows.append(Row("soak", f"{name}, median", statistics.median(values), "s"))
            rows.append(Row("soak", f"{name}, max", max(values), "s"))
    if r.error_after_recovery_m:
        rows.append(
            Row(
                "soak",
                "tracking error 5 s after a recovery, median",
                statistics.median(r.error_after_recovery_m),
                "m",
            )
        )
        rows.append(
            Row(
                "soak",
                "tracking error 5 s after a recovery, max",
                max(r.error_after_recovery_m),
                "m",
            )
        )
    if r.crash:
        print(f"crash: {r.crash}", file=sys.stderr)
    return rows


if __name__ == "__main__":
    report(run(float(sys.argv[1]) if len(sys.argv) > 1 else 30.0), "soak")
