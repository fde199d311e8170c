"""Checksums used on the wire: CRC-16/XMODEM (VESC, VN-100 binary) and XOR-8 (VN-100 ASCII)."""

from __future__ import annotations

from binascii import crc_hqx
from functools import reduce
from operator import xor


def crc16_xmodem(data: bytes | bytearray | memoryview, crc: int = 0) -> int:
    """CRC-16/XMODEM: poly 0x1021, init 0 (or ``crc`` to continue), no reflection, no xorout."""
    # binascii's CRC-CCITT is exactly this CRC (same polynomial, MSB first, caller's initial
    # value, no final XOR) and runs in C: the VN-100 decoder checks ~100k packets/s with it.
    return crc_hqx(data, crc)


def xor8(data: bytes | bytearray | memoryview) -> int:
    """XOR of every byte: the VN-100's 8-bit sentence checksum."""
    return reduce(xor, bytes(data), 0)
