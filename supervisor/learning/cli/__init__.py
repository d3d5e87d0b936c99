"""`supervisor train | evolve | td3 | clone | tune | export | evaluate`: registered into the `supervisor` command, one
module per command family (ppo, paths, evaluate) beside what they share (common).

Only argparse is imported at module level, so `supervisor run` never pays for (or depends on) torch, SB3,
gymnasium or the simulator; each handler imports what it needs. (`supervisor run` does not even import this
package: supervisor/cli.py registers stubs that import it only when a research command runs.)
"""

from __future__ import annotations

import argparse

from supervisor.learning.cli.evaluate import add_evaluate, add_export
from supervisor.learning.cli.paths import add_clone, add_evolve, add_td3
from supervisor.learning.cli.ppo import add_train, add_tune


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add train, evolve, td3, clone, tune, export and evaluate to the `supervisor` command's subparsers."""
    for add in (add_train, add_evolve, add_td3, add_clone, add_tune, add_export, add_evaluate):
        add(subparsers)


def main(argv: list[str] | None = None) -> int:
    """Standalone entry (python -m supervisor.learning.cli ...), for use before the daemon CLI wires us in."""
    import sys

    parser = argparse.ArgumentParser(prog="supervisor")
    sub = parser.add_subparsers(dest="command", required=True)
    register(sub)
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    return int(args.func(args) or 0)
