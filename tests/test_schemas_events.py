"""The /events vocabulary: each text is written as the files have always had it and reads back."""

from __future__ import annotations

import pytest

from imulog.schemas.events import (
    POSITIONS,
    Disconnect,
    Hold,
    disconnect_text,
    hold_text,
    overflow_text,
    parse_disconnect,
    parse_hold,
    parse_overflow,
    position_axis,
    replace_hold_end,
)

END = 1_273_482_000_123_456_789


@pytest.mark.parametrize(
    ("hold", "text"),
    [
        (Hold(3), "rep=3"),
        (Hold(3, END), f"rep=3 end={END}"),
        (Hold(2, interrupted=True), "rep=2 interrupted"),
    ],
)
def test_hold_text_round_trips(hold: Hold, text: str) -> None:
    assert hold_text(*hold) == text
    assert parse_hold(text) == hold


def test_hold_fields_are_read_leniently() -> None:
    assert parse_hold("rep = 4, held") == Hold(4)
    assert parse_hold("") == Hold(None)
    assert parse_hold("end=12") == Hold(None)  # not a stamp in ns since the epoch
    assert replace_hold_end(f"rep=1 end={END}", "end=3.000 s") == "rep=1 end=3.000 s"


@pytest.mark.parametrize(
    ("gap", "text"),
    [
        (Disconnect("/dev/ttyUSB0", 2.5), "port=/dev/ttyUSB0 gap=2.500 s"),
        (
            Disconnect("socket://10.0.0.2:9000", 12.25, back=False),
            "port=socket://10.0.0.2:9000 gap=12.250 s (not back before the end)",
        ),
    ],
)
def test_disconnect_text_round_trips(gap: Disconnect, text: str) -> None:
    assert disconnect_text(*gap) == text
    assert parse_disconnect(text) == gap


def test_other_texts_are_not_disconnects() -> None:
    assert parse_disconnect("7 reads dropped: the writer fell behind") is None
    assert parse_disconnect("port=COM3") is None


def test_overflow_text_round_trips() -> None:
    assert overflow_text(7) == "7 reads dropped: the writer fell behind"
    assert parse_overflow(overflow_text(7)) == 7
    assert parse_overflow("port=COM3 gap=1.000 s") is None


def test_positions_name_an_axis_and_a_sign() -> None:
    assert [position_axis(p) for p in POSITIONS] == [
        (0, 1.0),
        (0, -1.0),
        (1, 1.0),
        (1, -1.0),
        (2, 1.0),
        (2, -1.0),
    ]
    with pytest.raises(ValueError, match="moving"):
        position_axis("moving")
