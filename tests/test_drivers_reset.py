"""``Parser.reset()``: a new stream after a reconnect. The buffered bytes and what the parser
learnt from the old stream are forgotten, the counters are kept."""

from __future__ import annotations

import pytest

from imulog.recorder.drivers import (
    PROTOCOLS,
    encode_imucsv,
    encode_motionnode,
    encode_motionnode_description,
    encode_vectornav_ymr,
    encode_witmotion,
    make_parser,
)
from imulog.recorder.drivers.witmotion import ACC, encode_frame

SF, AR, MAG = (0.1, 0.2, 9.8), (0.01, -0.02, 0.03), (2e-5, 0.0, -4e-5)
CSV = {"columns": "t_us=0,ax=1,ay=2,az=3,gx=4,gy=5,gz=6"}

#: Per protocol, the bytes of a new stream that make exactly one sample. WitMotion: a run, then
#: the first frame of the next one (the parser knows a run is over when the next one starts).
ONE_SAMPLE = {
    "witmotion": encode_witmotion(SF, AR, MAG) + encode_frame(ACC, [0, 0, 2048, 2500]),
    "vectornav": encode_vectornav_ymr((0.0, 0.0, 0.0), MAG, SF, AR),
    "imucsv": encode_imucsv(0, 0, SF, AR, MAG),
    "csv": b"0,0.1,0.2,9.8,0.01,-0.02,0.03\n",
    "motionnode": encode_motionnode_description() + encode_motionnode([(1, SF, AR, MAG)]),
}


def test_every_protocol_is_covered() -> None:
    assert set(ONE_SAMPLE) == set(PROTOCOLS)


def _feed(protocol: str, reset: bool) -> tuple[list, dict[str, int]]:
    """A sample, half a frame, (a reset), a whole frame: the last samples and the counters."""
    whole = ONE_SAMPLE[protocol]
    parser = make_parser(protocol, CSV if protocol == "csv" else {})
    assert len(parser.feed(whole, 1)) == 1
    assert parser.feed(whole[:5], 2) == []  # half a frame: buffered, nothing counted yet
    if reset:
        parser.reset()
    return parser.feed(whole, 5), vars(parser.stats)


@pytest.mark.parametrize("protocol", sorted(PROTOCOLS))
def test_reset_drops_the_partial_frame_and_keeps_the_counters(protocol: str) -> None:
    """Fed a sample and then half a frame, reset, then a whole frame: exactly the one sample a
    new parser makes of it, and the counters hold both streams. Without the reset the half
    frame spoils the next (a lost or garbled sample, or a rejected frame counted)."""
    new = make_parser(protocol, CSV if protocol == "csv" else {})
    expected = new.feed(ONE_SAMPLE[protocol], 5)
    assert len(expected) == 1
    both = {k: 2 * v for k, v in vars(new.stats).items()}
    assert _feed(protocol, reset=True) == (expected, both)
    assert _feed(protocol, reset=False) != (expected, both)
