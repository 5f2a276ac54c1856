"""PCK tables of estimator A's 2D front ends (markdown and CSV); the PCK itself is :mod:`pipeline.common.metrics`."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from datagen.core.files import atomic_write_text


def _pct(v: float) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100.0 * v:.1f}"


def _columns(rows: Mapping[str, Mapping[str, Any]]) -> list[str]:
    cols: list[str] = []
    for r in rows.values():
        for g in r["groups"]:
            if g not in cols:
                cols.append(g)
    return cols


def pck_table_markdown(rows: Mapping[str, Mapping[str, Any]]) -> str:
    """Markdown table of :func:`group_pck` results, one row per entry of ``rows`` (name -> result).

    Values are percentages with one decimal ("-" where no joint counted); the last columns are
    Total (mean of the groups), the persons scored and the joints counted.
    """
    cols = _columns(rows)
    head = "| | " + " | ".join(c.capitalize() for c in cols) + " | Total | persons | joints |"
    sep = "|---|" + "---:|" * (len(cols) + 3)
    lines = [head, sep]
    for name, r in rows.items():
        vals = [_pct(r["groups"].get(c, math.nan)) for c in cols]
        persons = r["n_persons"] - r["n_persons_no_norm"]
        joints = sum(r["counts"].values())
        lines.append(f"| {name} | " + " | ".join(vals) + f" | {_pct(r['total'])} | {persons} | {joints} |")
    return "\n".join(lines) + "\n"


def write_pck_csv(path: str | Path, rows: Mapping[str, Mapping[str, Any]]) -> Path:
    """Write :func:`group_pck` results as CSV (atomically): one row per entry, PCK as fractions.

    Columns: ``name, alpha, <group>..., total, pooled, persons, joints``; an undefined PCK is empty.
    """
    cols = _columns(rows)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["name", "alpha", *cols, "total", "pooled", "persons", "joints"])

    def f(v: float) -> str:
        return "" if math.isnan(v) else f"{v:.6f}"

    for name, r in rows.items():
        w.writerow([name, r["alpha"], *[f(r["groups"].get(c, math.nan)) for c in cols], f(r["total"]),
                    f(r["pooled"]), r["n_persons"] - r["n_persons_no_norm"], sum(r["counts"].values())])
    return atomic_write_text(path, buf.getvalue())
