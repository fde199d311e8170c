"""The shape of the code: the longest functions and the lines of each device driver.

    python benchmarks/code_shape.py [--top N] [--json] [ROOT]

Why these figures: a function past ~60 lines is doing several things, and a driver that is
more than I/O has protocol logic in the wrong room. Lines are the source lines of a function
from its ``def`` to its last statement, docstring included; a driver's are its file's lines.
Run it on two checkouts (``git worktree add``) to compare before and after.
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
from pathlib import Path

PACKAGES = ("automata", "firmware_protocol")
DRIVERS = ("vesc", "vn100", "hokuyo", "localization", "heartbeat", "joystick")


def longest_functions(root: Path, top: int) -> list[tuple[int, str]]:
    found = []
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            tree = ast.parse(path.read_text(), str(path))
            for node in ast.walk(tree):
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    assert node.end_lineno is not None
                    lines = node.end_lineno - node.lineno + 1
                    where = f"{path.relative_to(root)}:{node.lineno} {node.name}"
                    found.append((lines, where))
    return sorted(found, reverse=True)[:top]


def driver_lines(root: Path) -> dict[str, int]:
    drivers = root / "automata" / "drivers"
    return {
        name: len((drivers / f"{name}.py").read_text().splitlines())
        for name in DRIVERS
        if (drivers / f"{name}.py").exists()
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", nargs="?", type=Path, default=Path(__file__).parent.parent)
    parser.add_argument("--top", type=int, default=8)
    parser.add_argument("--json", action="store_true", help="one JSON object")
    args = parser.parse_args()
    functions = longest_functions(args.root, args.top)
    drivers = driver_lines(args.root)
    if args.json:
        print(json.dumps({"longest_functions": functions, "driver_lines": drivers}))
        return 0
    print("longest functions (lines):")
    for lines, where in functions:
        print(f"  {lines:4d}  {where}")
    print("driver lines:", ", ".join(f"{k} {v}" for k, v in drivers.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
