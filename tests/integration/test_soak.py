"""The soak test's short variant (2 simulated minutes); ``python -m benchmarks.soak`` runs
the 30-minute one."""

from pathlib import Path

from benchmarks.soak_harness import run_soak


def test_two_minutes_of_random_faults_in_lock_step(tmp_path: Path) -> None:
    report = run_soak(2.0, tmp_path, seed=7)
    assert report.crashes == 0, report.crash
    assert report.exit_reason == "FINISHED"
    assert sum(report.faults.values()) >= 3 and report.failsafe_entries >= 2
    assert report.out_of_limit_setpoints == 0 and report.setpoints == report.periods
    assert report.log_messages_lost == 0
    assert len(report.time_to_stop_command_s) == report.failsafe_entries
    # a stale pose is noticed after pose_timeout_s (0.2 s) plus at most a period (20 ms)
    assert max(report.time_to_stop_command_s) <= 0.2 + 0.02 + 1e-9
    assert report.error_after_recovery_m and max(report.error_after_recovery_m) < 0.05
