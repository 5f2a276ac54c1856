"""Progress reporting for :func:`datagen.core.data.fetch`: a tqdm bar on a terminal, plain lines otherwise."""

from __future__ import annotations

import sys
import threading
from typing import Any, TextIO

MIB = 1024 * 1024


class Progress:
    """Thread-safe byte and file counter over a known total.

    On a terminal (or ``bar=True``) it draws a tqdm bar over the total bytes; otherwise
    it prints a plain line to ``stream`` every ``every`` files (default: about every 5 %
    of the files) and at the end. ``bar=False`` with ``quiet=True`` prints nothing.
    """

    def __init__(self, total_bytes: int, total_files: int, stream: TextIO | None = None,
                 bar: bool | None = None, every: int | None = None, quiet: bool = False) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.total_bytes = total_bytes
        self.total_files = total_files
        self.every = every if every is not None else max(1, total_files // 20)
        self.quiet = quiet
        self.bytes = 0
        self.files = 0
        self.failed = 0
        self._lock = threading.Lock()
        self._bar: Any = None
        isatty = getattr(self.stream, "isatty", None)
        if bar is None:
            bar = bool(isatty and isatty()) and not quiet
        if bar:
            try:
                from tqdm import tqdm
            except ImportError:  # pragma: no cover - tqdm is a dependency
                tqdm = None
            if tqdm is not None:
                self._bar = tqdm(total=total_bytes, unit="B", unit_scale=True, unit_divisor=1024,
                                 desc="fetch", file=self.stream, dynamic_ncols=True)

    def add_bytes(self, n: int) -> None:
        """Count ``n`` bytes (negative when a download restarts and its bytes are discarded)."""
        with self._lock:
            self.bytes += n
            if self._bar is not None:
                self._bar.update(n)

    def file_done(self, failed: bool = False) -> None:
        """Count one finished file (fetched, skipped or failed)."""
        with self._lock:
            self.files += 1
            self.failed += int(failed)
            if self._bar is not None:
                self._bar.set_postfix_str(f"{self.files}/{self.total_files} files", refresh=False)
            elif not self.quiet and (self.files % self.every == 0 or self.files == self.total_files):
                self._line()

    def message(self, text: str) -> None:
        """Print a message line without breaking the bar."""
        if self.quiet:
            return
        with self._lock:
            if self._bar is not None:
                self._bar.write(text, file=self.stream)
            else:
                print(text, file=self.stream, flush=True)

    def close(self) -> None:
        """Close the bar (if any)."""
        with self._lock:
            if self._bar is not None:
                self._bar.close()
                self._bar = None

    def _line(self) -> None:
        failed = f", {self.failed} failed" if self.failed else ""
        print(f"fetch: {self.files}/{self.total_files} files, {self.bytes / MIB:.1f} of "
              f"{self.total_bytes / MIB:.1f} MiB{failed}", file=self.stream, flush=True)
