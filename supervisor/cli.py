"""Command line of `supervisor`: the companion-computer daemon and its tools."""

from __future__ import annotations

import argparse
import sys


def build_parser() -> argparse.ArgumentParser:
    return argparse.ArgumentParser(prog="supervisor", description="the companion-computer daemon and its tools")


def main(argv: list[str] | None = None) -> int:
    build_parser().parse_args(argv)
    print("supervisor: not built yet", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
