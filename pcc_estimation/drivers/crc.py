"""Table-driven, non-reflected CRC-16 (the family both device protocols use)."""

from __future__ import annotations

from functools import cache

__all__ = ["crc16"]


@cache
def _table(poly: int) -> tuple[int, ...]:
    table = []
    for b in range(256):
        crc = b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ poly) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


def crc16(data: bytes, poly: int, init: int) -> int:
    """CRC-16 of ``data``, MSB first, no reflection, no final xor.

    ``poly=0x1021, init=0xFFFF`` is CRC-16/CCITT-FALSE (the IMU frames, ``firmware/FRAME.md``);
    ``poly=0x8005, init=0`` the Dynamixel Protocol 2.0 CRC.
    """
    table = _table(poly)
    crc = init
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ table[((crc >> 8) ^ byte) & 0xFF]
    return crc
