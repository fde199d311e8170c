"""`automata import BAG... --out DIR`: the paper's stack's rosbags as recordings.

Imported by ``automata.cli`` when the command runs; rosbags (the ``import`` extra) only then.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path

from automata import config as config_mod
from automata import exit_codes
from automata.config import ConfigError
from automata.rosbag_import import topic_map
from automata.rosbag_import.errors import BagImportError
from automata.rosbag_import.topic_map import IMU_FRAMES, TopicMap, TopicMapError

INSTALL: str = "pip install 'automata-ikd[import]' (rosbags)"

# flag -> TopicMap field
_TOPIC_FLAGS: dict[str, str] = {
    "--imu-topic": "imu",
    "--odom-topic": "odom",
    "--vesc-topic": "vesc",
    "--command-topic": "ackermann",
    "--joystick-topic": "joystick",
    "--pose-topic": "pose",
    "--scan-topic": "scan",
}


def configure(parser: argparse.ArgumentParser, name: str) -> None:
    d = TopicMap()
    parser.add_argument(
        "bags", nargs="+", type=Path, metavar="BAG", help="ROS 1 .bag, ROS 2 bag dir or .mcap"
    )
    parser.add_argument("--out", required=True, type=Path, help="the recordings' directory (new)")
    parser.add_argument(
        "--topics", type=Path, metavar="FILE", help="a topic map (YAML); the flags override it"
    )
    for flag, field in _TOPIC_FLAGS.items():
        parser.add_argument(flag, dest=field, default=None, help=f"default {getattr(d, field)}")
    parser.add_argument("--command-from", choices=("auto", "ackermann", "joystick"), default=None)
    parser.add_argument("--odom-from", choices=("auto", "odom", "vesc"), default=None)
    parser.add_argument(
        "--imu-frame",
        choices=IMU_FRAMES,
        default=None,
        help="the bag's IMU frame (frd: the VectorNav driver's default; flu: REP 103; "
        "vectornav_enu: its tf_ned_to_enu)",
    )
    parser.add_argument(
        "--config",
        default="ut_automata",
        help="the car's config, for its ERPM gain and wheelbase (default: the shipped ut_automata)",
    )
    parser.add_argument("--json", action="store_true", help="one JSON object per bag")


def run(args: argparse.Namespace) -> int:
    if importlib.util.find_spec("rosbags") is None:
        print(f"automata import: error: rosbags is not installed: {INSTALL}", file=sys.stderr)
        return exit_codes.USAGE
    from automata.rosbag_import.importer import import_bags

    try:
        tm = topic_map.load(args.topics) if args.topics else TopicMap()
        tm = tm.replace(
            **{field: getattr(args, field) for field in _TOPIC_FLAGS.values()},
            command_from=args.command_from,
            odom_from=args.odom_from,
            imu_frame=args.imu_frame,
        )
        cfg = config_mod.load(config_mod.locate(args.config))
        summaries = import_bags(args.bags, args.out, tm, cfg)
    except (BagImportError, TopicMapError, ConfigError) as e:
        print(f"automata import: error: {e}", file=sys.stderr)
        return exit_codes.USAGE
    for s in summaries:
        if args.json:
            print(
                json.dumps(
                    {
                        "bag": str(s.bag),
                        "files": [str(f) for f in s.files],
                        "counts": s.counts,
                        "sources": s.sources,
                        "seconds": s.seconds,
                        "imu_rate_hz": s.imu_rate_hz,
                    }
                )
            )
        else:
            made = ", ".join(f"{n} {t} (from {s.sources[t]})" for t, n in s.counts.items())
            print(f"{s.bag} -> {', '.join(map(str, s.files))}: {s.seconds:.1f} s: {made}")
    return exit_codes.OK
