"""What every research command shares: the command line as typed, the contract and autopilot flags, the
output checks made before any work, the optional export, and the guard that turns bad input into one line."""

from __future__ import annotations

import argparse
from pathlib import Path


def command_line(args: argparse.Namespace | None = None) -> str:
    """The command as typed (stored in every trained model and policy file)."""
    import shlex
    import sys

    argv = getattr(args, "argv", None)
    if argv is None:
        argv = sys.argv[1:]
    return "supervisor " + " ".join(shlex.quote(a) for a in argv)


def param_overrides(text_items: list[str] | None) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in text_items or []:
        name, sep, value = item.partition("=")
        try:
            if not sep:
                raise ValueError
            out[name.strip()] = float(value)
        except ValueError:
            raise SystemExit(f"supervisor: --param {item!r}: expected NAME=VALUE, e.g. PSC_VELXY_P=2.0") from None
    return out


def add_contract_args(p: argparse.ArgumentParser) -> None:
    """--box / --scaling-factor / --steps-u: the policy contract a command trains (defaults: the paper's)."""
    d = "(default %(default)s)"
    p.add_argument("--box", type=float, default=20.0, help="bounding box edge (the longest leg), m " + d)
    p.add_argument("--scaling-factor", type=float, default=0.12, help="setpoint offset = box * this * action " + d)
    p.add_argument("--steps-u", type=int, default=31, help="physics steps (10 ms) per action " + d)


def add_contract_version_arg(p: argparse.ArgumentParser) -> None:
    """--contract-version: the observation contract a command trains (RunSettings.contract_version)."""
    p.add_argument("--contract-version", type=int, choices=(1, 2), default=1,
                   help="observation contract (DESIGN.md section 2): 1 the paper's 12 values, 2 plus the leg frame, "
                   "the next leg's preview and the previous action (default %(default)s)")


def add_autopilot_args(p: argparse.ArgumentParser, airframe_note: str = "") -> None:
    """--param / --params-file (read back by autopilot_params) and --airframe (its help ending in
    ``airframe_note``)."""
    p.add_argument("--param", action="append", metavar="NAME=VALUE",
                   help="autopilot parameter override (ArduPilot name and units), repeatable")
    p.add_argument("--params-file", help="autopilot parameters from an ArduPilot .parm file")
    p.add_argument("--airframe", metavar="FILE.yaml",
                   help="the vehicle's airframe file (sim_bridge/airframes/*.yaml; default: the Tarot T-18); pair "
                        "it with its autopilot's --params-file" + airframe_note)


def autopilot_params(args: argparse.Namespace) -> dict[str, float]:
    """--params-file, then the --param overrides on top."""
    params: dict[str, float] = {}
    if args.params_file:
        from sim_bridge.params import read_parm

        try:
            params.update(read_parm(args.params_file))
        except OSError as exc:
            raise ValueError(f"--params-file {args.params_file}: {exc.strerror or exc}") from None
    params.update(param_overrides(args.param))
    return params


def check_writable(path: str | None, what: str, suffix: str | None = None) -> None:
    """Refuse an output that cannot be written before hours of work go into it (a missing or read-only
    directory, a wrong suffix), with the flag's name.

    :raises ValueError: naming ``what`` and the reason
    """
    if not path:
        return
    out = Path(path)
    if suffix is not None and out.suffix != suffix:
        raise ValueError(f"{what} {path}: expected a {suffix} file")
    if out.is_dir():  # else found only when the result is renamed into place, after all the work
        raise ValueError(f"{what} {path}: is a directory, expected a file name")
    check_directory_writable(out.parent, f"{what} {path}")




def check_model_outputs(args: argparse.Namespace) -> None:
    """-o (the model .zip) and --export (the policy .npz) of a training command, checked before its run."""
    check_writable(args.output, "-o", ".zip")
    check_writable(args.export, "--export", ".npz")


def add_model_output_args(p: argparse.ArgumentParser) -> None:
    """-o, --export and --no-progress of the path learners (evolve, td3, clone)."""
    p.add_argument("-o", "--output", required=True, help="model file (.zip)")
    p.add_argument("--export", metavar="NPZ", help="also export the policy to this .npz")
    p.add_argument("--no-progress", action="store_true", help="no progress lines")

def check_directory_writable(directory: Path, what: str) -> None:
    """Make ``directory`` (as the command would) and write a file in it: os.access says yes to root even on
    /proc, a real probe does not. :raises ValueError: naming ``what``"""
    import os
    import tempfile

    try:
        directory.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-check-", dir=directory)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        reason = ("a part of the path is a file, not a directory" if isinstance(exc, (FileExistsError,
                  NotADirectoryError)) else exc.strerror or exc)
        raise ValueError(f"{what}: cannot write there ({reason})") from None


def export_if_asked(model_path: object, npz: str | None) -> None:
    """--export NPZ of train and evolve: check and write the numpy policy beside the model."""
    if npz:
        from supervisor.learning.export import export

        _, err = export(model_path, npz)
        print(f"exported {npz} (numpy vs SB3 (float64) max difference {err:.2e})")


def guarded(handler):  # type: ignore[no-untyped-def]
    """Bad input (a missing or corrupt file, an invalid setting) ends with a one-line reason and exit 1.
    SIGTERM (a batch scheduler, `kill`, systemd) is handled as Ctrl-C is, so what was learnt is kept
    (NAME_interrupted.zip, tune's best so far); exit 143 instead of 130."""

    def run(args: argparse.Namespace) -> int:
        import signal
        import sys

        from supervisor.learning import interrupt

        name = handler.__name__.removeprefix("_cmd_")
        with interrupt.stops_as_interrupt():
            try:
                return int(handler(args) or 0)
            except (ValueError, OSError) as exc:  # ContractError is a ValueError
                print(f"supervisor {name}: {exc}", file=sys.stderr)
                return 1
            except KeyboardInterrupt as exc:
                terminated = interrupt.received_signal() == signal.SIGTERM
                how = "terminated (SIGTERM)" if terminated else "interrupted"
                print(f"supervisor {name}: {how}" + (f" {exc}" if str(exc) else ""), file=sys.stderr)
                return 128 + signal.SIGTERM if terminated else 130

    run.__name__ = handler.__name__
    return run
