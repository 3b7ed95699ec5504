"""Checksums of the device protocols (shared/protocols/README.md), as pure functions."""

from __future__ import annotations

import binascii


def nmea_xor(body: bytes) -> int:
    """XOR of every byte of ``body`` (the bytes between ``$`` and ``*``), 0-255."""
    x = 0
    for b in body:
        x ^= b
    return x


def crc16_xmodem(body: bytes) -> int:
    """CRC-16/XMODEM of ``body`` (polynomial 0x1021, initial 0), 0-65535."""
    return binascii.crc_hqx(body, 0)


def sum8(data: bytes) -> int:
    """Low byte of the sum of ``data`` (WitMotion frames: bytes 0-9, header included)."""
    return sum(data) & 0xFF


def split_checked(
    sentence: bytes, *, allow_crc16: bool = False, accept_unchecked: bool = False
) -> tuple[bytes, str]:
    """Split ``$BODY*CC`` into ``(BODY, status)`` after checking its checksum.

    ``status`` is ``"ok"``, ``"bad"`` (checksum mismatch or malformed checksum field), ``"none"``
    (no ``*``) or ``"unchecked"`` (the literal ``*XX``, only recognised when ``accept_unchecked``).
    ``CC`` is two hex digits of :func:`nmea_xor`, or with ``allow_crc16`` four hex digits of
    :func:`crc16_xmodem`. Hex digits may be upper or lower case.
    """
    star = sentence.rfind(b"*")
    if star < 0:
        return sentence[1:], "none"
    body = sentence[1:star]
    cc = sentence[star + 1 :]
    if accept_unchecked and cc == b"XX":
        return body, "unchecked"
    if len(cc) == 2 and _is_hex(cc):
        return body, "ok" if int(cc, 16) == nmea_xor(body) else "bad"
    if allow_crc16 and len(cc) == 4 and _is_hex(cc):
        return body, "ok" if int(cc, 16) == crc16_xmodem(body) else "bad"
    return body, "bad"


def _is_hex(text: bytes) -> bool:
    return all(c in b"0123456789abcdefABCDEF" for c in text)
