"""The LiDAR's one bridge for either topology, set up from the runtime's own config.

    python3 -m automata.bridges.lidar [--config /etc/automata/car.yaml] [--topic scan]
        [--frame laser]

Which way the scans go follows the ``lidar`` section the runtime reads (docs/lidar.md), so the
two sides cannot disagree on a port or on the scan's steps:

- ``lidar.transport: tcp`` with ``lidar.republish``: the runtime owns the sensor; this node
  receives its copies on the republish address and publishes them on ``/scan``
  (``automata.bridges.udp_scan``);
- ``lidar.transport: udp``: urg_node owns it; this node forwards its ``/scan`` to the
  runtime's input at ``lidar.bind_host``:``lidar.port`` (``automata.bridges.urg_udp``);
- ``lidar.transport: tcp`` without ``republish``: the runtime owns the sensor and shares no
  scans: there is nothing to bridge, a usage error naming both keys.

``--first-step``, ``--last-step`` and ``--cluster`` come from the same section. The runtime's
config is read only here, where the node starts; ROS is imported only when the node runs.
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from automata import config as config_mod
from automata import exit_codes
from automata.bridges import udp_scan, urg_udp
from automata.config import ConfigError, LidarConfig

log = logging.getLogger(__name__)

DEFAULT_CONFIG: Final = Path("/etc/automata/car.yaml")  # where the installer puts the car's

NOTHING_TO_BRIDGE: Final = (
    "lidar.transport is tcp and lidar.republish is empty: the runtime owns the sensor and "
    "shares no scans, so there is nothing to bridge (set lidar.republish to give ENML its "
    "scans, or lidar.transport: udp when urg_node owns the sensor)"
)


@dataclass(frozen=True, slots=True)
class Direction:
    """Which bridge runs, and the arguments the ``lidar`` section gives it."""

    name: str  # the module that does the work
    argv: tuple[str, ...]
    main: Callable[[Sequence[str] | None], int]


def direction(lidar: LidarConfig, topic: str, frame: str) -> Direction:
    """The bridge the ``lidar`` section asks for; a ConfigError when it asks for none."""
    steps = (
        "--first-step",
        str(lidar.first_step),
        "--last-step",
        str(lidar.last_step),
        "--cluster",
        str(lidar.cluster),
        "--topic",
        topic,
    )
    if lidar.transport == "udp":
        target = ("--host", lidar.bind_host, "--port", str(lidar.port))
        return Direction("urg_udp", (*target, *steps), urg_udp.main)
    republish = lidar.republish_target
    if republish is None:
        raise ConfigError([config_mod.Problem("lidar.republish", NOTHING_TO_BRIDGE)])
    host, port = republish
    receive = ("--bind", host, "--port", str(port), "--frame", frame)
    return Direction("udp_scan", (*receive, *steps), udp_scan.main)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="the runtime's")
    parser.add_argument("--topic", default=urg_udp.DEFAULT_TOPIC, help="the ROS scan topic")
    parser.add_argument(
        "--frame", default=udp_scan.DEFAULT_FRAME, help="header.frame_id (runtime owns)"
    )
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    try:
        lidar = config_mod.load(args.config).lidar
        chosen = direction(lidar, args.topic, args.frame)
    except ConfigError as e:
        log.error("%s", e if e.source is not None else f"{args.config}: {e}")
        return exit_codes.USAGE
    log.info("lidar topology %s: running %s %s", lidar.topology, chosen.name, " ".join(chosen.argv))
    return chosen.main(list(chosen.argv))


if __name__ == "__main__":
    raise SystemExit(main())
