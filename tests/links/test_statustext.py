"""STATUSTEXT chunks joined as ArduPilot sends them (MAVLink 2 ``id`` / ``chunk_seq``)."""

from rover_driver.links.statustext import StatustextJoiner

RATE_TEXT = "Requested rate for message ID 30 too fast. Increase SCHED_LOOP_RATE"


def test_a_single_chunk_message_is_given_out_at_once() -> None:
    assert StatustextJoiner().feed("Arm: Need Position Estimate", 0, 0) == [
        "Arm: Need Position Estimate"
    ]


def test_two_chunks_of_one_id_make_the_vehicles_whole_sentence() -> None:
    joiner = StatustextJoiner()
    assert joiner.feed(RATE_TEXT[:50], 7, 0) == []
    assert joiner.feed(RATE_TEXT[50:], 7, 1) == [RATE_TEXT]


def test_a_text_of_exactly_50_bytes_ends_with_an_empty_chunk() -> None:
    joiner = StatustextJoiner()
    assert joiner.feed("x" * 50, 3, 0) == []
    assert joiner.feed("", 3, 1) == ["x" * 50]


def test_chunks_arriving_out_of_order_are_put_in_sequence() -> None:
    joiner = StatustextJoiner()
    assert joiner.feed("a" * 50, 9, 0) == []
    assert joiner.feed("b" * 50, 9, 1) == []
    assert joiner.feed("end", 9, 2) == ["a" * 50 + "b" * 50 + "end"]


def test_a_message_whose_last_chunk_is_lost_is_given_out_when_the_next_one_comes() -> None:
    joiner = StatustextJoiner()
    assert joiner.feed(RATE_TEXT[:50], 4, 0) == []
    assert joiner.feed("Arm: Need Position Estimate", 0, 0) == [
        RATE_TEXT[:50],
        "Arm: Need Position Estimate",
    ]


def test_trailing_nul_padding_is_not_part_of_the_text() -> None:
    assert StatustextJoiner().feed("ArduPilot Ready\x00\x00\x00", 0, 0) == ["ArduPilot Ready"]
