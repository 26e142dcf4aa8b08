"""Identical warnings are logged once, then at most every interval with a count."""

import logging

from rover_driver.throttle import ThrottledLog


def test_repeats_within_the_interval_are_counted_and_reported_with_the_next_one(caplog) -> None:
    now = [0.0]
    throttled = ThrottledLog(logging.getLogger("t"), interval_s=5.0, clock=lambda: now[0])
    with caplog.at_level(logging.WARNING, "t"):
        logged = []
        for k in range(50):  # one a tenth of a second for 5 s
            now[0] = k * 0.1
            logged.append(throttled.warning("setpoint not sent: link is not open"))
        now[0] = 5.0
        logged.append(throttled.warning("setpoint not sent: link is not open"))
    assert logged.count(True) == 2 and logged[0] and logged[-1]
    assert [r.getMessage() for r in caplog.records] == [
        "setpoint not sent: link is not open",
        "setpoint not sent: link is not open (49 more like this in 5.0 s)",
    ]


def test_different_messages_are_throttled_separately(caplog) -> None:
    throttled = ThrottledLog(logging.getLogger("t"), clock=lambda: 0.0)
    with caplog.at_level(logging.WARNING, "t"):
        assert throttled.warning("a") and throttled.warning("b")
        assert not throttled.warning("a")
    assert [r.getMessage() for r in caplog.records] == ["a", "b"]
