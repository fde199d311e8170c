"""Checksums used on the wire: CRC-16/XMODEM (VESC, VN-100 binary) and XOR-8 (VN-100 ASCII)."""

from __future__ import annotations

from functools import reduce
from operator import xor


def _make_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_TABLE = _make_table()


def crc16_xmodem(data: bytes | bytearray | memoryview, crc: int = 0) -> int:
    """CRC-16/XMODEM: poly 0x1021, init 0 (or ``crc`` to continue), no reflection, no xorout."""
    table = _TABLE
    for byte in bytes(data):
        crc = ((crc << 8) & 0xFF00) ^ table[(crc >> 8) ^ byte]
    return crc


def xor8(data: bytes | bytearray | memoryview) -> int:
    """XOR of every byte: the VN-100's 8-bit sentence checksum."""
    return reduce(xor, bytes(data), 0)
