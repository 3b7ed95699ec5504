"""The parser registry: every protocol name builds a parser with the common interface."""

from __future__ import annotations

import pytest

from imulog.recorder.drivers import PARSERS, make_parser
from imulog.recorder.drivers.base import ParserStats
from imulog.schemas.errors import ImulogError

OPTIONS = {"csv": {"columns": "t_us=0,ax=1,ay=2,az=3,gx=4,gy=5,gz=6"}}


def test_registry_names() -> None:
    assert set(PARSERS) == {"witmotion", "vectornav", "imucsv", "csv", "motionnode"}


@pytest.mark.parametrize("name", sorted(PARSERS))
def test_each_parser_has_the_interface(name: str) -> None:
    p = PARSERS[name](**OPTIONS.get(name, {}))
    assert p.name == name
    assert p.stats == ParserStats()
    assert p.feed(b"", 0) == []
    assert isinstance(p.feed(bytes(range(256)) * 4, 1), list)


def test_make_parser_options() -> None:
    p = make_parser("witmotion", "mag_scale_t=1.5e-7")
    assert p.mag_scale_t == 1.5e-7
    assert make_parser("vectornav", "accept_unchecked=yes").accept_unchecked is True
    for bad in ("mag_scale_t=abc", "mag_scale_t=-1", "node_id=1"):
        with pytest.raises(ImulogError, match="witmotion options"):
            make_parser("witmotion", bad)
