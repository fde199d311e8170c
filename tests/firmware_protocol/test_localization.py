"""LOC2 datagram codec: the layout byte by byte, every rejection rule, round trips."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_protocol import EncodeError, FramingError, ProtocolError, UnsupportedMessage
from firmware_protocol import localization as loc
from firmware_protocol.localization import Pose2D

POSE = Pose2D(seq=7, stamp=1_700_000_000.25, x=1.5, y=-2.25, theta=0.5, map_name="lab")
# Built field by field from the table in PROTOCOLS.md, not with the codec's struct.
GOLDEN = (
    b"LOC2"
    + bytes([1, 0, 0, 0])
    + (7).to_bytes(4, "little")
    + struct.pack("<d", 1_700_000_000.25)
    + struct.pack("<f", 1.5)
    + struct.pack("<f", -2.25)
    + struct.pack("<f", 0.5)
    + bytes([3])
    + b"lab"
)


def test_layout_golden() -> None:
    assert loc.HEADER_SIZE == 33
    assert loc.MAX_DATAGRAM == 96
    assert loc.encode(POSE) == GOLDEN
    assert loc.decode(GOLDEN) == POSE
    assert loc.decode(bytearray(GOLDEN)) == POSE
    assert loc.decode(memoryview(GOLDEN)) == POSE


def test_offsets() -> None:
    data = loc.encode(Pose2D(0xDEADBEEF, -1.0, 2.0, 3.0, -math.pi, "é" * 31))
    assert data[:4] == b"LOC2"
    assert data[4] == 1
    assert data[5:8] == b"\0\0\0"
    assert int.from_bytes(data[8:12], "little") == 0xDEADBEEF
    assert struct.unpack_from("<d", data, 12) == (-1.0,)
    assert struct.unpack_from("<fff", data, 20) == (
        2.0,
        3.0,
        struct.unpack("<f", struct.pack("<f", -math.pi))[0],
    )
    assert data[32] == 62
    assert data[33:].decode() == "é" * 31
    assert len(data) == 95


def test_empty_map_name_and_longest() -> None:
    empty = Pose2D(1, 0.0, 0.0, 0.0, 0.0)
    assert len(loc.encode(empty)) == 33
    assert loc.decode(loc.encode(empty)) == empty
    longest = Pose2D(1, 0.0, 0.0, 0.0, 0.0, "m" * 63)
    assert loc.decode(loc.encode(longest)) == longest


def _with(offset: int, raw: bytes, base: bytes = GOLDEN) -> bytes:
    return base[:offset] + raw + base[offset + len(raw) :]


@pytest.mark.parametrize(
    ("datagram", "error", "match"),
    [
        (b"", loc.BadLength, "0 bytes"),
        (b"LO", loc.BadLength, "2 bytes"),
        (_with(0, b"LOC1"), loc.BadMagic, "magic b'LOC1'"),
        (b"HTTP/1.1 200 OK\r\n" * 3, loc.BadMagic, "magic"),
        (_with(4, b"\x02"), loc.UnsupportedVersion, "version 2"),
        (_with(4, b"\x00"), loc.UnsupportedVersion, "version 0"),
        (GOLDEN[:20], loc.BadLength, "20 bytes"),
        (GOLDEN[:32], loc.BadLength, "header alone is 33"),
        (_with(5, b"\x00\x01\x00"), loc.BadPadding, "padding"),
        (_with(7, b"\xff"), loc.BadPadding, "padding"),
        (GOLDEN[:-1], loc.BadLength, "truncated"),
        (_with(32, b"\x05"), loc.BadLength, "truncated"),
        (GOLDEN + b"\0", loc.BadLength, "trailing bytes"),
        (_with(32, b"\x02"), loc.BadLength, "trailing bytes"),
        (_with(32, b"\x40") + b"m" * 61, loc.BadMapName, "length 64"),
        (_with(32, b"\xff") + b"m" * 252, loc.BadMapName, "length 255"),
        (_with(12, struct.pack("<d", math.nan)), loc.NonFiniteValue, "stamp is nan"),
        (_with(12, struct.pack("<d", -math.inf)), loc.NonFiniteValue, "stamp is -inf"),
        (_with(20, struct.pack("<f", math.inf)), loc.NonFiniteValue, "x is inf"),
        (_with(24, struct.pack("<f", math.nan)), loc.NonFiniteValue, "y is nan"),
        (_with(28, struct.pack("<f", -math.inf)), loc.NonFiniteValue, "theta is -inf"),
        (_with(33, b"\xffab"), loc.BadMapName, "not valid UTF-8"),
        (_with(33, b"a\xc3"), loc.BadMapName, "not valid UTF-8"),
        (_with(33, b"\xed\xa0\x80"), loc.BadMapName, "not valid UTF-8"),  # a surrogate
    ],
)
def test_decode_rejects(datagram: bytes, error: type[ProtocolError], match: str) -> None:
    with pytest.raises(error, match=match):
        loc.decode(datagram)


def test_error_tree() -> None:
    assert issubclass(loc.BadMagic, FramingError)
    assert issubclass(loc.BadLength, FramingError)
    assert issubclass(loc.BadPadding, FramingError)
    assert issubclass(loc.UnsupportedVersion, UnsupportedMessage)
    for error in (loc.NonFiniteValue, loc.BadMapName):
        assert issubclass(error, ProtocolError)


@pytest.mark.parametrize(
    ("pose", "match"),
    [
        (Pose2D(-1, 0.0, 0.0, 0.0, 0.0), "seq -1"),
        (Pose2D(1 << 32, 0.0, 0.0, 0.0, 0.0), "seq"),
        (Pose2D(0, math.nan, 0.0, 0.0, 0.0), "stamp nan"),
        (Pose2D(0, 0.0, math.inf, 0.0, 0.0), "x inf"),
        (Pose2D(0, 0.0, 0.0, -math.inf, 0.0), "y -inf"),
        (Pose2D(0, 0.0, 0.0, 0.0, math.nan), "theta nan"),
        (Pose2D(0, 0.0, 3.5e38, 0.0, 0.0), "does not fit in f32"),
        (Pose2D(0, 0.0, 0.0, -1e300, 0.0), "does not fit in f32"),
        (Pose2D(0, 0.0, 0.0, 0.0, 0.0, "m" * 64), "64 bytes"),
        (Pose2D(0, 0.0, 0.0, 0.0, 0.0, "é" * 32), "64 bytes"),
        (Pose2D(0, 0.0, 0.0, 0.0, 0.0, "\ud800"), "UTF-8"),
    ],
)
def test_encode_refuses_what_decode_rejects(pose: Pose2D, match: str) -> None:
    with pytest.raises(EncodeError, match=match):
        loc.encode(pose)


def test_f32_rounding_at_the_edge() -> None:
    f32_max = struct.unpack("<f", b"\xff\xff\x7f\x7f")[0]
    assert loc.decode(loc.encode(Pose2D(0, 0.0, f32_max, -f32_max, 0.0))).x == f32_max
    # x is rounded to f32 on the wire.
    assert (
        loc.decode(loc.encode(Pose2D(0, 0.0, 0.1, 0.0, 0.0))).x
        == struct.unpack("<f", struct.pack("<f", 0.1))[0]
    )


_F32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
_NAMES = st.text(st.characters(exclude_categories=["Cs"]), max_size=63).filter(
    lambda s: len(s.encode()) <= 63
)


@given(
    st.builds(
        Pose2D,
        seq=st.integers(0, 0xFFFF_FFFF),
        stamp=st.floats(allow_nan=False, allow_infinity=False),
        x=_F32,
        y=_F32,
        theta=_F32,
        map_name=_NAMES,
    )
)
@settings(max_examples=100)
def test_round_trip(pose: Pose2D) -> None:
    data = loc.encode(pose)
    assert len(data) == loc.HEADER_SIZE + len(pose.map_name.encode())
    assert loc.decode(data) == pose


@given(st.binary(max_size=120))
@settings(max_examples=200)
def test_random_bytes_raise_only_protocol_errors(data: bytes) -> None:
    try:
        pose = loc.decode(data)
    except ProtocolError:
        return
    assert loc.encode(pose) == data


@given(st.integers(0, len(GOLDEN) * 8 - 1))
@settings(max_examples=100)
def test_bit_flips_decode_to_a_valid_pose_or_raise(bit: int) -> None:
    data = bytearray(GOLDEN)
    data[bit // 8] ^= 1 << (bit % 8)
    try:
        pose = loc.decode(bytes(data))
    except ProtocolError:
        return
    # LOC2 has no checksum (UDP has one); a flipped value still has to be a valid pose.
    assert loc.encode(pose) == bytes(data)
