"""The README's "First flight by hand", pasted line by line as a newcomer would: every shell line of its code
blocks runs in order (the `&` lines as background processes, started here and stopped by the walk-through's own
`kill %N`), against a fresh real `sim-bridge` at the README's speed-up, and prints the output the README shows.

Only what a shared test machine needs is rewritten: the loopback ports become free ones, `/tmp/` a temporary
directory, and `.venv/bin/` the bin directory of the interpreter running the tests (a clean clone's `.venv`).
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import textwrap
import threading
from dataclasses import dataclass, field
from pathlib import Path

from tests.simproc import free_port, wait_for

REPO = Path(__file__).resolve().parents[2]
README = REPO / "README.md"
SECTION = "First flight by hand"
EXPECTED_PREFIX = "#   "  # a README comment line showing what the command above prints
FOREGROUND_TIMEOUT_S = 120.0
BACKGROUND_READY_S = 180.0  # the first simulator start on a fresh clone compiles its kernels
STATUS_POLL_S = 90.0  # `supervisor status` is repeated until it shows what the README says (the flight takes time)


@dataclass
class Step:
    command: str
    expected: list[str] = field(default_factory=list)

    @property
    def background(self) -> bool:
        return self.command.rstrip().endswith("&")


def walkthrough_blocks(readme: str) -> list[str]:
    """The ```sh blocks of the README's walk-through section, dedented (they sit inside a numbered list)."""
    start = readme.index(f"\n## {SECTION}\n")
    end = readme.index("\n## ", start + 1)
    return [textwrap.dedent(b) for b in re.findall(r"^ *```sh\n(.*?)^ *```", readme[start:end], re.M | re.S)]


def parse_steps(block: str) -> list[Step]:
    """Commands (a heredoc or a `\\` continuation kept whole) with the expected-output lines under each."""
    steps: list[Step] = []
    lines = block.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        i += 1
        if line.startswith(EXPECTED_PREFIX):
            assert steps, f"expected output before any command: {line!r}"
            steps[-1].expected.append(line[len(EXPECTED_PREFIX):])
            continue
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        command = [line]
        heredoc = re.search(r"<<'?(\w+)'?", line)
        while i < len(lines) and (heredoc or command[-1].endswith("\\")):
            command.append(lines[i])
            i += 1
            if heredoc and command[-1] == heredoc.group(1):
                break
        steps.append(Step("\n".join(command)))
    return steps


def test_the_parser_reads_commands_heredocs_and_expected_output() -> None:
    block = "a --x &\n#   ready …\n# a comment\ncat > f <<'EOF'\nk: v\nEOF\nb \\\n  --y\n#   one\n#   two\n"
    steps = parse_steps(block)
    assert [s.command for s in steps] == ["a --x &", "cat > f <<'EOF'\nk: v\nEOF", "b \\\n  --y"]
    assert [s.expected for s in steps] == [["ready …"], [], ["one", "two"]]
    assert steps[0].background and not steps[1].background


def shows(expected: str, output: list[str]) -> bool:
    """An output line equal to ``expected``, runs of spaces counted as one and `…` standing for anything."""
    pattern = ".*".join(re.escape(part) for part in " ".join(expected.split()).split("…"))
    return any(re.fullmatch(pattern, " ".join(line.split())) for line in output)


def test_shows_matches_whole_lines() -> None:
    assert shows("state idle", ["state       idle"]) and shows("mode LAND", ["mode LAND"])
    assert not shows("mode LAND", ["mode LAND (armed)"])
    assert shows("supervisor ready after … s", ["supervisor ready after 0.051 s"])


class Background:
    """A `&` line: its output is kept as it comes (the terminal it would print to)."""

    def __init__(self, command: str, env: dict[str, str]) -> None:
        self.command = command
        self.lines: list[str] = []
        self.proc = subprocess.Popen(["bash", "-c", f"exec {command.rstrip().removesuffix('&').strip()}"],
                                     cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)
            raise AssertionError(f"{self.command!r} did not stop within 15 s of SIGTERM") from None


def test_the_first_flight_by_hand_runs_as_written(tmp_path: Path) -> None:
    blocks = walkthrough_blocks(README.read_text())
    steps = [step for block in blocks for step in parse_steps(block)]
    commands = [s.command for s in steps]
    assert any(c.startswith(".venv/bin/sim-bridge") for c in commands), commands
    assert any(c.startswith(".venv/bin/supervisor fly") for c in commands), commands
    assert any(c.startswith("kill %") for c in commands), "the walk-through must say how to stop the processes"
    assert all(s.command.startswith((".venv/bin/", "cat >", "kill %")) for s in steps), \
        "every command is reachable without activating the venv"

    udp, tcp = free_port("udp"), free_port("tcp")
    bin_dir = str(Path(sys.executable).parent)

    def local(text: str) -> str:
        # /tmp/ first: the clone (and so bin_dir) may itself live under /tmp (CI's clean clone does)
        text = text.replace("/tmp/", f"{tmp_path}/").replace(".venv/bin/", f"{bin_dir}/")
        return text.replace("127.0.0.1:14550", f"127.0.0.1:{udp}").replace("127.0.0.1:5760", f"127.0.0.1:{tcp}")

    env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1")
    jobs: list[Background] = []
    try:
        for step in steps:
            command, expected = local(step.command), [local(e) for e in step.expected]
            if step.background:
                job = Background(command, env)
                jobs.append(job)
                for line in expected:
                    wait_for(lambda job=job, line=line: shows(line, job.lines) or job.proc.poll() is not None,
                             BACKGROUND_READY_S, f"{line!r} from {step.command!r}")
                    assert shows(line, job.lines), f"{step.command!r} exited:\n" + "\n".join(job.lines[-30:])
                continue
            if command.startswith("kill %"):
                for n in re.findall(r"%(\d+)", command):
                    rc = jobs[int(n) - 1].stop()
                    assert rc == 0, f"job %{n} ({jobs[int(n) - 1].command!r}) exited {rc}"
                continue

            def run(command: str = command) -> subprocess.CompletedProcess[str]:
                return subprocess.run(["bash", "-c", command], cwd=REPO, env=env, capture_output=True, text=True,
                                      timeout=FOREGROUND_TIMEOUT_S)

            res = run()
            if " status " in f"{command} ":  # repeated until the flight has got where the README says
                def arrived(expected: list[str] = expected) -> bool:
                    nonlocal res
                    res = run()
                    return res.returncode == 0 and all(shows(e, res.stdout.splitlines()) for e in expected)

                wait_for(arrived, STATUS_POLL_S, f"{step.command!r} to show {expected}", poll_s=0.2)
            output = (res.stdout + res.stderr).splitlines()
            assert res.returncode == 0, f"{step.command!r} exited {res.returncode}:\n{res.stderr}{res.stdout}"
            missing = [e for e in expected if not shows(e, output)]
            assert not missing, f"{step.command!r} did not print {missing}; it printed:\n" + "\n".join(output)
    except BaseException:
        for job in jobs:
            print(f"--- {job.command}\n" + "\n".join(job.lines[-40:]), file=sys.stderr)
        raise
    finally:
        for job in jobs:
            if job.proc.poll() is None:
                job.stop()
    assert all(job.proc.returncode == 0 for job in jobs)
    assert (tmp_path / "flight.png").stat().st_size > 0
    assert len(list((tmp_path / "flights").glob("flight-*.jsonl"))) == 1
