"""Temporal smoothing of per-frame joints (both estimators): Savitzky-Golay within runs of good frames.

``scipy.signal.savgol_filter`` (scipy is in the lock files) fits a polynomial of degree
``polyorder`` to a window of ``window`` consecutive frames around each frame and takes its value
there: jitter (frame-to-frame noise) is averaged out while a motion's shape up to that degree is
kept, and there is no lag (the window is centred). It runs separately on every **run** of
consecutive frames with status ``ok``: a gap (no person, unreadable frame, low confidence) ends a
run, so nothing is smoothed across it and nothing is filled in. A run shorter than the window is
smoothed with the largest odd window that fits (> ``polyorder``), or left raw when even that does
not fit. Units are whatever the input is (pixels for 2D, metres for 3D); frames are source indices.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np

#: Default window (frames; odd) and polynomial degree.
DEFAULT_WINDOW = 9
DEFAULT_POLYORDER = 2


def runs(good: Sequence[bool]) -> Iterator[tuple[int, int]]:
    """``(start, stop)`` (stop exclusive) of every run of consecutive True values in ``good``."""
    start = None
    for i, g in enumerate([*good, False]):
        if g and start is None:
            start = i
        elif not g and start is not None:
            yield start, i
            start = None


def savgol_runs(values: np.ndarray, good: Sequence[bool], window: int = DEFAULT_WINDOW,
                polyorder: int = DEFAULT_POLYORDER) -> np.ndarray:
    """Savitzky-Golay smoothing of ``values`` (F, ...) along frames, run by run of ``good`` frames.

    Returns an array like ``values`` with NaN at frames that are not ``good``.
    """
    from scipy.signal import savgol_filter

    if window < 1 or polyorder < 0 or polyorder >= window:
        raise ValueError(f"smoothing: need window >= 1 and 0 <= polyorder < window, got {window}, {polyorder}")
    values = np.asarray(values, dtype=np.float64)
    out = np.full_like(values, np.nan)
    for a, b in runs(good):
        n = b - a
        w = min(window, n if n % 2 else n - 1)
        if w <= polyorder or w < 3:
            out[a:b] = values[a:b]
        else:
            out[a:b] = savgol_filter(values[a:b], w, polyorder, axis=0, mode="interp")
    return out


def jitter(values: np.ndarray, reference: np.ndarray | None = None) -> float:
    """Mean norm of the second difference (per frame^2, the input's unit) of ``values`` (F, J, D),
    minus the ``reference``'s (the labels) when given: the acceleration that is noise, not motion."""
    acc = np.diff(np.asarray(values, dtype=np.float64), n=2, axis=0)
    if reference is not None:
        acc = acc - np.diff(np.asarray(reference, dtype=np.float64), n=2, axis=0)
    return float(np.nanmean(np.linalg.norm(acc, axis=-1)))


__all__ = ["DEFAULT_POLYORDER", "DEFAULT_WINDOW", "jitter", "runs", "savgol_runs"]
