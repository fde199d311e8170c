"""The `automata` command.

Each subcommand lives in the package that owns it and is imported only when it runs (so
`automata run` on the car never imports torch). A command module provides
``configure(parser)`` to add its arguments and ``run(args) -> int`` for the exit status.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

# name -> (module, one-line help). The module is imported when the command's parser is built.
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("automata.runtime_cli", "drive autonomously (the systemd service runs this)"),
    "collect": (
        "automata.runtime_cli",
        "data collection with recording: joystick, random or route drive",
    ),
    "devices": ("automata.drivers.devices_cli", "probe every configured device and report"),
    "check-config": ("automata.config_cli", "validate a config file and print it resolved"),
    "train": ("automata.learn.cli", "train an IKD model from recordings (training box)"),
    "export": ("automata.learn.cli", "export a training checkpoint to ONNX (training box)"),
    "evaluate-model": ("automata.learn.cli", "offline metrics of a model on recordings"),
    "import": (
        "automata.rosbag_import.cli",
        "ROS 1/2 bags of the paper's stack as recordings, to train from (training box)",
    ),
    "replay": (
        "automata.replay.cli",
        "the control step offline on a recording, with a model: before driving it",
    ),
    "bench": ("automata.bench.cli", "the mocked car: lap, experiment"),
    "viz": ("automata.viz.cli", "Foxglove: the layout that opens ready"),
}


def build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="automata", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    wanted = next((a for a in argv if a in COMMANDS), None)
    for name, (module_name, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        # Only the chosen command's module is imported: the others may need packages
        # (torch, matplotlib) that this machine does not have.
        if name == wanted:
            module = importlib.import_module(module_name)
            module.configure(p, name)
            p.set_defaults(_module=module)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser(argv).parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose > 1 else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    status: int = args._module.run(args)
    return status


if __name__ == "__main__":
    sys.exit(main())
