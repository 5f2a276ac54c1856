"""Helpers of tests/test_readme_commands.py: read the README's command lines, rewrite them to a tiny size, run them.

The README is the source of truth: :func:`readme_commands` extracts every command line of its
```bash blocks (``\\`` continuations joined, ``# comments`` stripped, blank lines skipped). The test's
table (:class:`Cmd` entries) says how each runs at a tiny size. A rewrite can only make a command
smaller or move its outputs: :meth:`Cmd.argv` replaces option values (``set``), appends options
(``add``), relocates output paths into a temporary folder and points ``../shared/data/`` at
``$POSESYNTH_DATA_DIR`` when that is set. It never changes the program, its module or subcommand.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
README = REPO_ROOT / "README.md"

#: Relative output folders of README commands; a token starting with one of these is relocated into the tmp root
#: (``out/ego`` -> ``TMP/out/ego``), so nothing under the user's out/, runs/ or dist/ is touched.
OUTPUT_ROOTS = ("out", "runs", "dist")
#: The shared data folder as the README names it; replaced by $POSESYNTH_DATA_DIR when that is set.
README_DATA_DIR = "../shared/data"

_FENCE = re.compile(r"^```bash[ \t]*\n(.*?)^```", re.S | re.M)


@dataclass(frozen=True)
class ReadmeCommand:
    """One command of the README: its text (canonical: comments stripped, tokens re-joined), argv, line number."""

    text: str
    argv: tuple[str, ...]
    line: int


def parse_commands(markdown: str) -> list[ReadmeCommand]:
    """Every command line of the ```bash blocks of ``markdown``, in order."""
    commands: list[ReadmeCommand] = []
    for block in _FENCE.finditer(markdown):
        first = markdown.count("\n", 0, block.start(1)) + 1
        pending, start = "", None
        for k, raw in enumerate(block.group(1).splitlines()):
            if start is None:
                start = first + k
            if raw.rstrip().endswith("\\"):
                pending += raw.rstrip()[:-1] + " "
                continue
            tokens = shlex.split(pending + raw, comments=True)
            if tokens:
                commands.append(ReadmeCommand(shlex.join(tokens), tuple(tokens), start))
            pending, start = "", None
        if pending.strip():
            raise ValueError(f"README.md line {start}: a '\\' continuation runs off the end of its bash block")
    return commands


def readme_commands(path: Path = README) -> list[ReadmeCommand]:
    """The command lines of the README."""
    return parse_commands(path.read_text(encoding="utf-8"))


def clean_env(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """The environment a user has: ``os.environ`` without PYTHONPATH and POSESYNTH_* (POSESYNTH_DATA_DIR kept)."""
    env = dict(os.environ if base is None else base)
    return {k: v for k, v in env.items()
            if k != "PYTHONPATH" and (not k.startswith("POSESYNTH_") or k == "POSESYNTH_DATA_DIR")}


@dataclass
class Run:
    """What a check gets: the tmp root, the argv that ran, the finished process and its wall time."""

    tmp: Path
    argv: list[str]
    proc: subprocess.CompletedProcess[str]
    seconds: float

    def path(self, readme_path: str) -> Path:
        """Where a README path (``out/ego``, ``runs/lift.pt``; ``{tmp}/x``: the tmp root's x) lives in this run."""
        return Path(relocate(readme_path.format(tmp=self.tmp), self.tmp))

    @property
    def output(self) -> str:
        return self.proc.stdout + self.proc.stderr


def relocate(token: str, tmp: Path, data_dir: str | None = None) -> str:
    """``token`` with a leading output root moved into ``tmp`` and the README's data dir moved to ``data_dir``."""
    for root in OUTPUT_ROOTS:
        if token == root or token.startswith(root + "/"):
            return str(tmp / token)
    if data_dir and (token == README_DATA_DIR or token.startswith(README_DATA_DIR + "/")):
        return data_dir + token[len(README_DATA_DIR):]
    return token


@dataclass
class Cmd:
    """How one README command runs at a tiny size (see the top of tests/test_readme_commands.py).

    key:     a literal prefix of the README command (as printed by the meta test: comments stripped,
             continuations joined, single spaces); it must match exactly one README command.
    set:     ``{"--num": "1"}``: replace the value of an option the README line has (fails if it has not).
    add:     options appended to the command (fails if the README line already has one of them).
    check:   ``check(run)`` raises (assert) when the result is wrong; exit status 0 is always checked first.
    timeout: seconds.
    ``{tmp}`` in ``set`` / ``add`` values is the tmp root (README ``out/x`` is ``{tmp}/out/x``).
    """

    key: str
    set: Mapping[str, str] = field(default_factory=dict)
    add: Sequence[str] = ()
    check: Callable[[Run], None] | None = None
    timeout: float = 300.0

    def matches(self, command: ReadmeCommand) -> bool:
        return command.text.startswith(self.key)

    def argv(self, command: ReadmeCommand, tmp: Path, data_dir: str | None = None) -> list[str]:
        """The argument list that runs ``command`` at this entry's size, outputs in ``tmp``."""
        argv = list(command.argv)
        for opt, value in self.set.items():
            if opt not in argv[1:-1]:
                raise AssertionError(f"{command.text!r}: the table sets {opt}, which this README command lacks")
            argv[argv.index(opt, 1) + 1] = value.format(tmp=tmp)
        for opt in self.add:
            if opt.startswith("-") and opt in argv:
                raise AssertionError(f"{command.text!r}: the table adds {opt}, which this README command has")
        argv += [a.format(tmp=tmp) for a in self.add]
        return [argv[0], *(relocate(a, tmp, data_dir) for a in argv[1:])]


def run_command(entry: Cmd, command: ReadmeCommand, tmp: Path) -> Run:
    """Run ``command`` as a user would (no shell, repository root, clean environment), at ``entry``'s size."""
    env = clean_env()
    argv = entry.argv(command, tmp, env.get("POSESYNTH_DATA_DIR"))
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(argv, cwd=REPO_ROOT, env=env, capture_output=True, text=True, timeout=entry.timeout,
                              check=False)
    except subprocess.TimeoutExpired as exc:
        def text(b: bytes | str | None) -> str:
            return b.decode(errors="replace") if isinstance(b, bytes) else (b or "")

        proc = subprocess.CompletedProcess(argv, -9, text(exc.stdout),
                                           text(exc.stderr) + f"\n[timed out after {entry.timeout:g} s]")
    return Run(tmp, argv, proc, time.perf_counter() - t0)
