"""What dataset generation shows on the terminal (bpy-free): one progress bar, warnings once, the summary.

Blender's own output (a line per written pass file, tile progress, device probing) goes to a
log file in the dataset folder (:func:`log_path`; :func:`datagen.core.blender_process.redirect_output`);
the terminal gets :class:`Progress` over the whole dataset (all shards and workers, counted
from the labels on disk when the rendering runs in other processes), each distinct warning
once, and the closing summary. Worker processes leave a status file next to their log
(:func:`write_status`) saying which render device they used and what they warned about.
"""

from __future__ import annotations

import sys
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TextIO

from datagen.core.files import atomic_write_json, load_json

#: Folder of the dataset that holds Blender's logs and the workers' status files.
LOG_DIR = "logs"


def log_path(out: Path, shard: tuple[int, int]) -> Path:
    """Blender's log of shard ``I`` of ``N`` in dataset ``out``."""
    return Path(out) / LOG_DIR / f"blender-shard-{shard[0]}-of-{shard[1]}.log"


def status_path(out: Path, shard: tuple[int, int]) -> Path:
    """The status file a worker of shard ``I`` of ``N`` writes (device, warnings, error)."""
    return Path(out) / LOG_DIR / f"shard-{shard[0]}-of-{shard[1]}.json"


def write_status(out: Path, shard: tuple[int, int], **fields: Any) -> None:
    """Merge ``fields`` into the shard's status file (atomically)."""
    path = status_path(out, shard)
    status = read_status(path)
    status.update(fields)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(path, status)


def read_status(path: Path) -> dict[str, Any]:
    """A status file's fields ({} when it does not exist or is unreadable)."""
    try:
        return dict(load_json(path))
    except (OSError, ValueError, TypeError):
        return {}


def all_statuses(out: Path) -> list[dict[str, Any]]:
    """The status files of every shard of ``out``, by file name."""
    return [read_status(p) for p in sorted((Path(out) / LOG_DIR).glob("shard-*-of-*.json"))]


class Progress:
    """One progress bar over a dataset: tqdm on a terminal, a plain line every ~5 % otherwise.

    Shows samples done of the total, samples per second and the time left; :meth:`message`
    prints a line (each distinct text once) without breaking the bar.
    """

    def __init__(self, total: int, done: int, label: str, stream: TextIO | None = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.total, self.count, self.initial = total, done, done
        self.start = time.time()
        self.label = label
        self.every = max(1, total // 20)
        self._last_line = done
        self._seen: set[str] = set()
        self.bar: Any = None
        isatty = getattr(self.stream, "isatty", None)
        if isatty is not None and isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=done, desc=label, unit="img", dynamic_ncols=True,
                            file=self.stream, smoothing=0.1)

    def set(self, count: int) -> None:
        """Set the number of samples done (counted elsewhere, e.g. on disk)."""
        if count > self.count:
            self.update(count - self.count)

    def update(self, n: int = 1) -> None:
        """Count ``n`` more samples done."""
        self.count += n
        if self.bar is not None:
            self.bar.update(n)
        elif self.count == self.total or self.count - self._last_line >= self.every:
            self._last_line = self.count
            elapsed = max(time.time() - self.start, 1e-9)
            rate = (self.count - self.initial) / elapsed
            left = (self.total - self.count) / rate if rate > 0 else float("inf")
            eta = f", {left:.0f} s left" if left != float("inf") and self.count < self.total else ""
            print(f"[{self.label}] {self.count}/{self.total} samples ({rate:.2f}/s{eta})", file=self.stream,
                  flush=True)

    def message(self, text: str) -> None:
        """Print ``text`` once (repeats of the same text are dropped)."""
        if text in self._seen:
            return
        self._seen.add(text)
        if self.bar is not None:
            self.bar.write(text, file=self.stream)
        else:
            print(text, file=self.stream, flush=True)

    def close(self) -> None:
        """Close the bar (if any)."""
        if self.bar is not None:
            self.bar.close()
            self.bar = None


@contextmanager
def warnings_once(report: Callable[[str], None], seen: list[str] | None = None) -> Iterator[list[str]]:
    """Route Python warnings to ``report`` as ``warning: TEXT`` lines; yields the distinct texts so far
    (``seen``, appended to before ``report`` is called)."""
    seen = [] if seen is None else seen
    previous = warnings.showwarning

    def show(message: Warning | str, category: type[Warning], *args: Any, **kwargs: Any) -> None:
        text = str(message)
        if text not in seen:
            seen.append(text)
            report(f"warning: {text}")

    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = show
        try:
            yield seen
        finally:
            warnings.showwarning = previous


__all__ = ["LOG_DIR", "Progress", "all_statuses", "log_path", "read_status", "status_path", "warnings_once",
           "write_status"]
