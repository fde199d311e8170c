"""Wire codec throughput: how much of one core each device's stream costs to decode/encode.

    python benchmarks/protocol_throughput.py [--json]

Figures: VN-100 binary packets decoded per second (the 200 Hz TimeStartup+AngularRate+Accel
packet, fed as the driver sees it: ~10 packets per read), VESC GET_VALUES replies decoded per
second, VESC commands (SET_RPM + SET_SERVO_POS) encoded per second, and microseconds per full
1081-step SCIP MD scan decoded. Each is the best of several repeats, so a busy neighbour on
this shared machine costs less than it would in a mean.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable

import numpy as np

from firmware_protocol import scip, vesc, vn100

REPEATS = 5


def best_rate(fn: Callable[[], int], repeats: int = REPEATS) -> float:
    """Items per second of the fastest of ``repeats`` runs of ``fn`` (which returns its count)."""
    best = 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        n = fn()
        best = max(best, n / (time.perf_counter() - t0))
    return best


def vn100_packets_per_s() -> float:
    fields = (
        vn100.CommonField.TIME_STARTUP,
        vn100.CommonField.ANGULAR_RATE,
        vn100.CommonField.ACCEL,
    )
    packets = [
        vn100.encode_binary(
            fields,
            {
                vn100.CommonField.TIME_STARTUP: 1_000_000_000 + i * 5_000_000,
                vn100.CommonField.ANGULAR_RATE: (0.01, -0.02, 0.03),
                vn100.CommonField.ACCEL: (0.1, 0.2, -9.81),
            },
        )
        for i in range(20_000)
    ]
    reads = [b"".join(packets[i : i + 10]) for i in range(0, len(packets), 10)]

    def run() -> int:
        decoder = vn100.Decoder()
        return sum(len(decoder.feed(r)) for r in reads)

    return best_rate(run)


def vesc_frames_per_s() -> float:
    reply = vesc.encode(
        vesc.Values(
            rpm=5536,
            v_in=16.4,
            tachometer=1234,
            temp_fet=31.5,
            temp_motor=40.0,
            avg_id=0.0,
            avg_iq=1.0,
            pid_pos=0.0,
            controller_id=0,
            temp_mos=(30.0, 30.0, 30.0),
            avg_vd=0.0,
            avg_vq=0.0,
            status=0,
        ),
        firmware=(6, 2),
    )
    stream = reply * 20_000
    reads = [stream[i : i + 4 * len(reply)] for i in range(0, len(stream), 4 * len(reply))]

    def run() -> int:
        decoder = vesc.Decoder("host", firmware=(6, 2))
        return sum(len(decoder.feed(r)) for r in reads)

    return best_rate(run)


def vesc_encode_per_s() -> float:
    def run() -> int:
        n = 20_000
        for i in range(n):
            vesc.encode(vesc.SetRpm(i))
        return n

    return best_rate(run)


def scip_scan_decode_us() -> float:
    rng = np.random.default_rng(0)
    block = scip.encode_scan("MD0000108001000", 1234567, rng.integers(20, 30000, 1081), remaining=0)
    n = 300

    def run() -> int:
        decoder = scip.Decoder()
        for _ in range(n):
            decoder.feed(block)
        return n

    return 1e6 / best_rate(run)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    figures = {
        "vn100_packets_per_s": round(vn100_packets_per_s()),
        "vesc_frames_per_s": round(vesc_frames_per_s()),
        "vesc_encode_per_s": round(vesc_encode_per_s()),
        "scip_scan_decode_us": round(scip_scan_decode_us(), 1),
    }
    if args.json:
        print(json.dumps(figures))
        return
    targets = {
        "vn100_packets_per_s": ">= 100000",
        "vesc_frames_per_s": ">= 100000",
        "vesc_encode_per_s": "(no target)",
        "scip_scan_decode_us": "<= 500",
    }
    print(f"{'figure':<24}{'value':>12}  target")
    for key, value in figures.items():
        print(f"{key:<24}{value:>12}  {targets[key]}")


if __name__ == "__main__":
    main()
