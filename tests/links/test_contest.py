"""The contest watch: a rate of one kind of rejection means a second sender."""

from rover_driver.links.contest import ContestWatch


def test_the_limit_within_a_second_is_a_contest_and_it_ends_a_second_after_the_last() -> None:
    watch = ContestWatch(3)
    watch.note(10.0)
    watch.note(10.4)
    assert not watch.contested(10.4)  # two of three
    watch.note(10.9)
    assert watch.contested(10.9)  # three within 0.9 s
    assert watch.contested(11.0)  # the oldest 1.0 s ago: still
    assert not watch.contested(11.01)


def test_rejections_spread_wider_than_the_window_are_glitches() -> None:
    watch = ContestWatch(3)
    for t in (0.0, 0.6, 1.2, 1.8, 2.4):  # one every 0.6 s: three always span 1.2 s
        watch.note(t)
        assert not watch.contested(t)
