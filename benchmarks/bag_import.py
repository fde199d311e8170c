"""`automata import`'s rate on a bag of the paper's stack: messages per second read,
converted and recorded, and the same per second of driving the bag holds.

    .venv/bin/python benchmarks/bag_import.py [--minutes 10] [--kind ros1|ros2|mcap]
        [--no-scans] [--json]

The bag is written first (not timed) with ``automata.rosbag_import.bag_writer``: ``--minutes``
of the topics UT Automata's car publishes at their rates: the VectorNav's ``/vectornav/IMU``
at 200 Hz, the VESC driver's ``/odom`` at 50 Hz, ``/ackermann_curvature_drive``, ENML's
``/localization`` and urg_node's 1081-beam ``/scan`` at 40 Hz each (``--no-scans``: without
them). Then one import of it (``import_bags``) is timed, wall clock, on this process's one
thread and the recorder's. Figures, not a test.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from automata.rosbag_import.bag_writer import ACKERMANN, IMU, LASER, LOCALIZATION, ODOM, Bag
from automata.rosbag_import.importer import import_bags

T0 = 1_700_000_000 * 10**9
# A 6 x 4 m room seen from its centre, with a few beams without a return.
ANGLES = (np.arange(1081) - 540) * (2 * np.pi / 1440)
ROOM = np.minimum(np.abs(3.0 / np.cos(ANGLES)), np.abs(2.0 / np.sin(ANGLES + 1e-9)))
ROOM[::50] = np.inf


def messages(bag: Bag, minutes: float, scans: bool) -> list[tuple[str, str, int, Any]]:
    out: list[tuple[str, str, int, Any]] = []
    steps = round(minutes * 60 * 200)
    for i in range(steps):  # 200 Hz
        t = T0 + i * 5_000_000
        w = 0.5 * math.sin(i / 400)
        out.append(("/vectornav/IMU", IMU, t, bag.imu(t, (0.2, 0.0, -9.81), (0.0, 0.0, -w))))
        if i % 4 == 0:  # 50 Hz
            out.append(("/odom", ODOM, t + 1, bag.odometry(t + 1, 2.0)))
        if i % 5 == 0:  # 40 Hz
            out.append(("/ackermann_curvature_drive", ACKERMANN, t + 2, bag.command(t + 2, 2.0, w)))
            pose = bag.pose(t + 3, 0.01 * i, 0.0, w, "GDC1")
            out.append(("/localization", LOCALIZATION, t + 3, pose))
            if scans:
                ranges = ROOM + 0.001 * (i % 100)
                out.append(("/scan", LASER, t + 4, bag.scan(t + 4, ranges)))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--kind", choices=("ros1", "ros2", "mcap"), default="ros1")
    parser.add_argument("--no-scans", action="store_true")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        bag = Bag(args.kind)
        path = bag.write(
            Path(tmp) / ("drive.bag" if args.kind == "ros1" else "drive"),
            messages(bag, args.minutes, not args.no_scans),
        )
        size = sum(p.stat().st_size for p in ([path] if path.is_file() else path.rglob("*")))
        start = time.perf_counter()
        (summary,) = import_bags([path], Path(tmp) / "out")
        seconds = time.perf_counter() - start
    figures = {
        "kind": args.kind,
        "bag_minutes": args.minutes,
        "bag_megabytes": round(size / 1e6, 1),
        "messages": summary.messages,
        "import_seconds": round(seconds, 2),
        "messages_per_second": round(summary.messages / seconds),
        "driving_seconds_per_second": round(summary.seconds / seconds, 1),
        "scans": not args.no_scans,
    }
    if args.json:
        print(json.dumps(figures))
        return
    print(
        f"{args.kind} bag, {args.minutes:g} min of driving ({figures['bag_megabytes']} MB, "
        f"{summary.messages} messages{'' if figures['scans'] else ', no scans'}): imported in "
        f"{seconds:.1f} s: {figures['messages_per_second']} messages/s, "
        f"{figures['driving_seconds_per_second']} s of driving per second"
    )


if __name__ == "__main__":
    main()
