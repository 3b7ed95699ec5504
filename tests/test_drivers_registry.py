"""The protocol table: every protocol name builds a parser with the common interface."""

from __future__ import annotations

import pytest

from imulog.recorder.drivers import EMULATED, PROTOCOLS, make_parser
from imulog.recorder.drivers.base import ParserStats
from imulog.schemas.errors import ImulogError

OPTIONS = {"csv": {"columns": "t_us=0,ax=1,ay=2,az=3,gx=4,gy=5,gz=6"}}


def test_table_names() -> None:
    assert list(PROTOCOLS) == ["witmotion", "vectornav", "imucsv", "csv", "motionnode"]
    assert EMULATED == ("witmotion", "vectornav", "imucsv", "motionnode")
    assert {p.name: p.transport for p in PROTOCOLS.values() if p.transport != "serial"} == {
        "motionnode": "tcp"
    }


@pytest.mark.parametrize("name", sorted(PROTOCOLS))
def test_each_parser_has_the_interface(name: str) -> None:
    p = make_parser(name, OPTIONS.get(name, {}))
    assert p.name == name and PROTOCOLS[name].name == name
    assert p.stats == ParserStats()
    assert p.feed(b"", 0) == []
    assert isinstance(p.feed(bytes(range(256)) * 4, 1), list)
    p.reset()


def test_unknown_protocol_and_keyword_options() -> None:
    with pytest.raises(ImulogError, match="unknown protocol 'nope' \\(known: witmotion, "):
        make_parser("nope", {})
    assert make_parser("witmotion", {"mag_scale_t": 2e-7}).mag_scale_t == 2e-7
    with pytest.raises(ImulogError, match="^witmotion options: mag_scale_t must be positive"):
        make_parser("witmotion", {"mag_scale_t": -1.0})


def test_make_parser_options() -> None:
    p = make_parser("witmotion", "mag_scale_t=1.5e-7")
    assert p.mag_scale_t == 1.5e-7
    assert make_parser("vectornav", "accept_unchecked=yes").accept_unchecked is True
    for bad in ("mag_scale_t=abc", "mag_scale_t=-1", "node_id=1"):
        with pytest.raises(ImulogError, match="witmotion options"):
            make_parser("witmotion", bad)
