"""Run scripts in a separate Blender process (``blender -b --python FILE -- ARGS``).

bpy-free: this is how the batch CLI, the Ray backend and the tests start Blender.
The child gets the repository root and the current Python environment's
site-packages on ``PYTHONPATH``, so a Debian Blender (Python 3.11, no numpy of its
own) imports numpy, OpenCV and OpenEXR from the project's venv while ``bpy`` stays
Blender's own. ``--python-exit-code 1`` makes a failing script fail the process.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TextIO

from datagen.core.paths import REPO_ROOT

#: Environment variable naming the Blender executable (default: ``blender`` on PATH).
BLENDER_ENV = "POSESYNTH_BLENDER"


class BlenderNotFoundError(FileNotFoundError):
    """No Blender executable was found."""


def find_blender() -> str:
    """Path of the Blender executable: ``$POSESYNTH_BLENDER`` or ``blender`` on PATH."""
    exe = os.environ.get(BLENDER_ENV) or shutil.which("blender")
    if not exe or not Path(exe).exists():
        raise BlenderNotFoundError(
            f"Blender executable not found (set {BLENDER_ENV} or install Debian's 'blender' package; "
            "scripts/setup.sh does that)"
        )
    return exe


def blender_env(base: dict[str, str] | None = None) -> dict[str, str]:
    """Environment for a Blender child: repo root and this venv's site-packages on PYTHONPATH."""
    env = dict(os.environ if base is None else base)
    paths = [str(REPO_ROOT), sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]
    if env.get("PYTHONPATH"):
        paths.append(env["PYTHONPATH"])
    env["PYTHONPATH"] = os.pathsep.join(dict.fromkeys(paths))
    return env


def blender_command(script: str | Path, args: Sequence[str] = (), blender: str | None = None) -> list[str]:
    """The argument list that runs ``script`` in background Blender with ``args`` after ``--``."""
    script = Path(script)
    if not script.is_file():
        # `blender -b --python DIR` silently does nothing: refuse anything but a file.
        raise FileNotFoundError(f"{script}: Blender's --python needs a script file")
    return [blender or find_blender(), "-b", "--factory-startup", "--python-exit-code", "1",
            "--python", str(script), "--", *map(str, args)]


def run_blender(script: str | Path, args: Sequence[str] = (), *, timeout: float | None = None,
                blender: str | None = None, capture: bool = True) -> subprocess.CompletedProcess[str]:
    """Run ``script`` in a fresh background Blender process and wait for it.

    Returns the completed process (``returncode`` 1 when the script raised). No shell
    is involved: the command is an argument list.
    """
    cmd = blender_command(script, args, blender)
    return subprocess.run(cmd, env=blender_env(), cwd=str(REPO_ROOT), timeout=timeout, text=True,
                          capture_output=capture, check=False)


@contextmanager
def redirect_output(log_path: str | Path) -> Iterator[TextIO]:
    """Send everything written to file descriptors 1 and 2 (Blender's C code included) to ``log_path``.

    Blender prints a line per written file, per tile and per warning straight to the
    process's stdout/stderr; inside this context those go to the log (appended). Yields a
    text stream on the terminal's original stderr, for the progress bar and the messages
    that matter. Everything is restored on exit, also after an exception.
    """
    log_path = Path(log_path)
    log_path.parent.mkdir(parents=True, exist_ok=True)
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    saved = {fd: os.dup(fd) for fd in (1, 2)}
    terminal = os.fdopen(os.dup(saved[2]), "w", buffering=1)
    log_fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    try:
        for fd in (1, 2):
            os.dup2(log_fd, fd)
        yield terminal
    finally:
        for stream in (sys.stdout, sys.stderr):
            stream.flush()
        for fd, orig in saved.items():
            os.dup2(orig, fd)
            os.close(orig)
        os.close(log_fd)
        terminal.close()


_EXIT_LOG: list[Path] = []


def redirect_output_at_exit(log_path: str | Path) -> None:
    """At interpreter exit, send file descriptors 1 and 2 to ``log_path`` (appended; the latest
    path given wins, the null device if it is gone).

    bpy prints its own teardown messages (4.2: ``Error: Not freed memory blocks: ...``) after
    every Python-level output is done; this keeps them out of the terminal and in the log.
    """
    import atexit

    if not _EXIT_LOG:
        atexit.register(_redirect_at_exit)
    _EXIT_LOG[:] = [Path(log_path)]


def _redirect_at_exit() -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    try:
        fd = os.open(_EXIT_LOG[0], os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    except OSError:
        fd = os.open(os.devnull, os.O_WRONLY)
    for target in (1, 2):
        os.dup2(fd, target)
    os.close(fd)
