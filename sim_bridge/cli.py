"""Command line of `sim-bridge`: the bundled Tarot T-18 simulator speaking MAVLink like ArduPilot Copter."""

from __future__ import annotations

import argparse
import sys


def build_parser() -> argparse.ArgumentParser:
    return argparse.ArgumentParser(
        prog="sim-bridge",
        description="the bundled Tarot T-18 simulator speaking MAVLink like ArduPilot Copter",
    )


def main(argv: list[str] | None = None) -> int:
    build_parser().parse_args(argv)
    print("sim-bridge: not built yet", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
