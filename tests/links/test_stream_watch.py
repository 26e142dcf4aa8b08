"""The stream watch's policy with worked times: a stream below half its granted rate is
asked for again at once, then after 1, 2, 4, 8 s; after 5 asks that did not hold it is a
problem; back at its rate it starts afresh; one that never flowed is not judged."""

from collections.abc import Callable

from rover_driver.links.stream_watch import StreamVerdict, StreamWatch

NAME = "LOCAL_POSITION_NED"


def _run(
    watch: StreamWatch, rate_at: Callable[[float], float], start_s: float, end_s: float
) -> dict[float, list[StreamVerdict]]:
    """Messages at ``rate_at(t)`` Hz from ``start_s`` to ``end_s`` (1 ms ticks); the watch
    checked each whole second, as the link's heartbeat thread does: its verdicts by time."""
    verdicts: dict[float, list[StreamVerdict]] = {}
    next_message_s = start_s
    for tick in range(round(start_s * 1000), round(end_s * 1000) + 1):
        t = tick / 1000
        rate_hz = rate_at(t)
        if rate_hz > 0.0 and t >= next_message_s:
            watch.arrived(NAME, t)
            next_message_s = t + 1.0 / rate_hz
        if tick % 1000 == 0 and (said := watch.check(t)):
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
