"""The stream watch's policy with worked times: a stream below half its granted rate is
asked for again at once, then after 1, 2, 4, 8 s; after 5 asks that did not hold it is a
problem; back at its rate it starts afresh; one that never flowed is not judged."""

from collections.abc import Callable

import pytest
from rover_driver.links.stream_watch import StreamVerdict, StreamWatch

NAME = "LOCAL_POSITION_NED"


def _run(
    watch: StreamWatch,
    rate_at: Callable[[float], float],
    start_s: float,
    end_s: float,
    check_ms: int = 1000,
) -> dict[float, list[StreamVerdict]]:
    """Messages at ``rate_at(t)`` Hz from ``start_s`` to ``end_s`` (1 ms ticks); the watch
    checked every ``check_ms`` (the link: every 25 ms): its verdicts by time."""
    verdicts: dict[float, list[StreamVerdict]] = {}
    next_message_s = start_s
    for tick in range(round(start_s * 1000), round(end_s * 1000) + 1):
        t = tick / 1000
        rate_hz = rate_at(t)
        if rate_hz > 0.0 and t >= next_message_s - 1e-9:
            watch.arrived(NAME, t)
            next_message_s = t + 1.0 / rate_hz
        if tick % check_ms == 0 and (said := watch.check(t)):
            verdicts[t] = said
    return verdicts


def test_a_stream_turned_down_is_asked_for_again_with_backoff_then_given_up() -> None:
    watch = StreamWatch()
    watch.granted(NAME, 40.0, 0.0)
    # 40 Hz as granted for 2 s, then a ground station sets it to 4 Hz and it stays there
    verdicts = _run(watch, lambda t: 40.0 if t < 2.0 else 4.0, 0.0, 40.0)
    assert sorted(verdicts) == [3.0, 4.0, 6.0, 10.0, 18.0, 26.0]  # at once, +1, +2, +4, +8 s
    assert [v[0].give_up for _, v in sorted(verdicts.items())] == [False] * 5 + [True]
    assert verdicts[3.0] == [StreamVerdict(NAME, 4.0, 40.0, give_up=False)]
    assert "below half of the 40 Hz granted after 5 asks" in watch.problem()
    assert "another ground station is setting stream rates" in watch.problem()


def test_a_stream_back_at_its_rate_starts_afresh() -> None:
    watch = StreamWatch()
    watch.granted(NAME, 40.0, 0.0)
    # turned down at 2 s, back at 3.5 s (the ask held), turned down again at 17 s (MAVProxy
    # re-requests every 15 s): asked for again at once each time, never given up
    verdicts = _run(watch, lambda t: 4.0 if 2.0 <= t < 3.5 or t >= 17.0 else 40.0, 0.0, 19.0)
    assert sorted(verdicts) == [3.0, 18.0, 19.0]
    assert watch.problem() == ""


def test_a_stream_that_never_flowed_is_not_judged() -> None:
    """A booting ArduPilot grants the position stream and sends nothing until its EKF has an
    origin (~20 s): that is the readiness wait's business, not a ground station's."""
    watch = StreamWatch()
    watch.granted(NAME, 40.0, 0.0)
    assert _run(watch, lambda t: 0.0 if t < 20.0 else 40.0, 0.0, 30.0) == {}
    assert watch.problem() == ""


def _only_verdict_after_40_hz_falls_to(
    rate_hz: float, from_s: float, end_s: float, check_ms: int
) -> tuple[float, StreamVerdict]:
    """The one verdict (its time, itself) of a 40 Hz stream that falls to ``rate_hz``."""
    watch = StreamWatch()
    watch.granted(NAME, 40.0, 0.0)
    verdicts = _run(watch, lambda t: 40.0 if t < from_s else rate_hz, 0.0, end_s, check_ms)
    [(at_s, [said])] = verdicts.items()
    return at_s, said


def test_a_stream_gone_silent_is_asked_for_within_three_periods() -> None:
    # 40 Hz (25 ms apart), MAVProxy's 4 Hz from 1.99 s: the message due at 2.000 s comes,
    # the next would come at 2.25 s, past a 0.2 s pose timeout. Checked every 10 ms, the
    # silence passes 3 periods (75 ms) at 2.08 s (silent 80 ms; at 2.07 s 70 ms): asked at
    # once, with the silence and the window's rate (1.100–2.000 s: 37 messages, 37 Hz)
    at_s, said = _only_verdict_after_40_hz_falls_to(4.0, 1.99, 2.2, check_ms=10)
    assert at_s == 2.08
    assert said.silent_s == pytest.approx(0.08) and said.measured_hz == 37.0
    assert said.text() == (
        "LOCAL_POSITION_NED stream silent 80 ms, granted 40 Hz: asking again (another ground "
        "station setting stream rates?)"
    )


def test_a_stream_that_only_slowed_is_asked_for_by_its_rate() -> None:
    # 15 Hz from 2 s (67 ms apart: never silent for 3 periods of 40 Hz, 75 ms). The window
    # of the last second at 2.825 s holds the 40 Hz messages at 1.850–1.975 (6) and the
    # 15 Hz ones at 2.000–2.800 (13): 19 Hz, below 20 for the first time (at 2.800: 7 + 13)
    at_s, said = _only_verdict_after_40_hz_falls_to(15.0, 2.0, 3.0, check_ms=25)
    assert at_s == 2.825
    assert said.silent_s == 0.0 and said.measured_hz == 19.0
    assert said.text().startswith("LOCAL_POSITION_NED stream at 19.0 Hz, granted 40 Hz")
