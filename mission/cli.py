"""Command line of `mission`: mission files, legs and MAVLink mission transfer."""

from __future__ import annotations

import argparse
import sys


def build_parser() -> argparse.ArgumentParser:
    return argparse.ArgumentParser(prog="mission", description="mission files, legs and MAVLink mission transfer")


def main(argv: list[str] | None = None) -> int:
    build_parser().parse_args(argv)
    print("mission: not built yet", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
