"""FakeHokuyo.blind/unblind: the steps nearest straight ahead answer an error code."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator

import numpy as np
import pytest

from automata.bench.wire.devices.fake_hokuyo import BLIND_CODE, FakeHokuyo
from automata.drivers.hokuyo import ranges_to_m
from firmware_protocol import scip

WAIT_S = 5.0
P = scip.UST_10LX
SOURCE = np.full(P.steps, 4000)


async def shot(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> np.ndarray:
    """One GD scan of every step, in mm as sent."""
    writer.write(b"GD0000108001\n")
    while True:
        item = scip.decode_block(await asyncio.wait_for(reader.readuntil(b"\n\n"), WAIT_S))
        if isinstance(item, scip.Scan):
            return np.asarray(item.ranges_mm)


@contextlib.asynccontextmanager
async def connected(
    fake: FakeHokuyo,
) -> AsyncIterator[tuple[asyncio.StreamReader, asyncio.StreamWriter]]:
    await fake.start()
    reader, writer = await asyncio.open_connection("127.0.0.1", fake.port)
    try:
        writer.write(b"BM\n")
        await asyncio.wait_for(reader.readuntil(b"\n\n"), WAIT_S)
        yield reader, writer
    finally:
        writer.close()
        with contextlib.suppress(ConnectionError):
            await writer.wait_closed()
        await fake.close()


async def test_blind_sends_error_codes_ahead_and_unblind_clears_them() -> None:
    fake = FakeHokuyo(lambda: SOURCE)
    async with connected(fake) as (reader, writer):
        np.testing.assert_array_equal(await shot(reader, writer), SOURCE)
        fake.blind()
        assert np.all(await shot(reader, writer) == BLIND_CODE)
        fake.blind(0.5)
        half = await shot(reader, writer)
        blinded = np.flatnonzero(half == BLIND_CODE)
        assert blinded.size == round(0.5 * P.steps)
        # One patch of the window, centred straight ahead.
        assert np.all(np.diff(blinded) == 1)
        assert abs((blinded[0] + blinded[-1]) / 2 - P.afrt) <= 0.5
        assert np.all(np.delete(half, blinded) == 4000)
        fake.unblind()
        np.testing.assert_array_equal(await shot(reader, writer), SOURCE)


async def test_a_blinded_step_is_an_error_code_to_the_driver() -> None:
    fake = FakeHokuyo(lambda: SOURCE)
    async with connected(fake) as (reader, writer):
        fake.blind(1.0)
        ranges = ranges_to_m((await shot(reader, writer)).astype(np.uint32), P.dmin_mm, P.dmax_mm)
        assert P.dmin_mm > BLIND_CODE
        assert np.all(np.isnan(ranges))


@pytest.mark.parametrize("fraction", [-0.1, 1.5, float("nan")])
def test_blind_needs_a_fraction(fraction: float) -> None:
    with pytest.raises(ValueError, match="fraction"):
        FakeHokuyo(lambda: SOURCE).blind(fraction)
