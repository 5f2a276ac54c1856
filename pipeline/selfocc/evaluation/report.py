"""The report of estimator A's evaluation (:mod:`pipeline.selfocc.evaluation.evaluate`): markdown, CSV, chart."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from datagen.core.files import atomic_write
from pipeline.selfocc.evaluation.evaluate import PAPER_A, SettingResult
from pipeline.selfocc.stage3d import data

# --------------------------------------------------------------------------- report

_CSV_FIELDS = ("setting", "test_set", "n", "failures", "low_confidence", "mpjpe_mm", "mpjpe_std_mm", "aligned_mm",
               "aligned_std_mm", "view_exact", "view_within1", "seconds_3d", "seconds_total", "description")
_VIEW_FIELDS = ("setting", "view", "azimuth_deg", "n", "mpjpe_mm", "aligned_mm", "view_exact", "view_within1")


def _csv_text(rows: list[dict[str, Any]], fields: Sequence[str]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(fields), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.4f}" if isinstance(v, float) else v) for k, v in r.items() if k in fields})
    return buf.getvalue()


def _write_text(path: Path, text: str) -> Path:
    return atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def per_joint_chart(results: Sequence[SettingResult], width: int = 1400, height: int = 640) -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB bar chart: aligned per-joint MPJPE (mm) of each setting (cv2 drawing)."""
    import cv2

    res = [r for r in results if r.n]
    img = np.full((height, width, 3), 255, np.uint8)
    if not res:
        return img
    names = res[0].joint_names
    vals = np.stack([r.err_aligned.mean(axis=0) for r in res])
    top = float(np.ceil(max(vals.max(), 1.0) / 50.0) * 50.0)
    left, right, up, bottom = 80, 300, 50, 130
    pw, ph = width - left - right, height - up - bottom
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(img, "Per-joint MPJPE after rigid alignment (mm), estimator A", (left, 30), font, 0.7, (0, 0, 0), 2,
                cv2.LINE_AA)
    for k in range(6):
        y = up + ph - round(ph * k / 5)
        cv2.line(img, (left, y), (left + pw, y), (220, 220, 220), 1)
        cv2.putText(img, f"{top * k / 5:.0f}", (left - 50, y + 5), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.line(img, (left, up), (left, up + ph), (0, 0, 0), 1)
    cv2.line(img, (left, up + ph), (left + pw, up + ph), (0, 0, 0), 1)
    label = "MPJPE (mm)"
    (tw, _), _ = cv2.getTextSize(label, font, 0.5, 1)
    tmp = np.full((20, tw + 4, 3), 255, np.uint8)
    cv2.putText(tmp, label, (2, 15), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    rot = np.ascontiguousarray(np.rot90(tmp))
    y0 = up + ph // 2 - rot.shape[0] // 2
    img[y0:y0 + rot.shape[0], 5:5 + rot.shape[1]] = rot
    hsv = np.array([[[int(170 * i / max(1, len(res))), 200, 210] for i in range(len(res))]], np.uint8)
    colours = [tuple(int(c) for c in row) for row in cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0]]
    group = pw / len(names)
    bw = max(1, int(group * 0.8 / len(res)))
    for j, name in enumerate(names):
        gx = left + int(j * group + group * 0.1)
        for s in range(len(res)):
            h = round(ph * min(vals[s, j], top) / top)
            x = gx + s * bw
            cv2.rectangle(img, (x, up + ph - h), (x + bw - 1, up + ph), colours[s], -1)
        tmp = np.full((18, 100, 3), 255, np.uint8)
        (nw, _), _ = cv2.getTextSize(name, font, 0.42, 1)
        cv2.putText(tmp, name, (max(0, 98 - nw), 13), font, 0.42, (0, 0, 0), 1, cv2.LINE_AA)  # ends at the axis
        rot = np.ascontiguousarray(np.rot90(tmp))
        cx = left + int((j + 0.5) * group) - rot.shape[1] // 2
        img[up + ph + 5:up + ph + 5 + rot.shape[0], cx:cx + rot.shape[1]] = rot
    cv2.putText(img, "joint", (left + pw // 2 - 20, height - 4), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    for s, r in enumerate(res):
        y = up + 10 + 24 * s
        cv2.rectangle(img, (left + pw + 15, y - 10), (left + pw + 30, y + 4), colours[s], -1)
        cv2.putText(img, f"{r.name} ({r.summary()['aligned_mm']:.0f})", (left + pw + 36, y + 3), font, 0.42,
                    (0, 0, 0), 1, cv2.LINE_AA)
    return img


def _fmt(v: float, digits: int = 1) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def _md_summary(results: Sequence[SettingResult], meta: dict[str, Any]) -> list[str]:
    """Title, the summary table and the settings."""
    lines = ["# Estimator A (paper A, self-occlusion monocular 3D pose): evaluation", "",
             f"Model: `{meta.get('checkpoint', '?')}` ({meta.get('model_summary', '')}). "
             f"Command: `{meta.get('command', '')}`.", "",
             "MPJPE in millimetres, mean (standard deviation over images); *absolute* = in the camera frame, no "
             "alignment; *aligned* = after a rigid alignment (rotation + translation, Procrustes) to the ground "
             "truth. Seconds per image on this machine's CPU (2 cores, shared).", "",
             "| setting | test set | n | failed | MPJPE abs. (mm) | MPJPE aligned (mm) | view exact | view +-1 | "
             "s/img 3D | s/img total |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        s = r.summary()
        lines.append(f"| {r.name} | {s['test_set']} | {s['n']} | {s['failures']} | {_fmt(s['mpjpe_mm'])} "
                     f"({_fmt(s['mpjpe_std_mm'])}) | {_fmt(s['aligned_mm'])} ({_fmt(s['aligned_std_mm'])}) | "
                     f"{_fmt(s['view_exact'], 2)} | {_fmt(s['view_within1'], 2)} | {_fmt(s['seconds_3d'], 3)} | "
                     f"{_fmt(s['seconds_total'], 3)} |")
    lines += ["", "Settings:", ""]
    for r in results:
        lines.append(f"* `{r.name}`: {r.description}" + (f"; {r.low_confidence} flagged low-confidence by the "
                                                          "front end" if r.low_confidence else ""))
    return lines


def _md_paper(results: Sequence[SettingResult]) -> list[str]:
    """Section "Side by side with paper A"."""
    lines: list[str] = []
    p = PAPER_A
    lines += ["## Side by side with paper A", "",
              "| | test data | 2D input | error (mm) | s/img |", "|---|---|---|---|---|",
              f"| paper A, Table 2 | HumanEva-I walking S1 / S2 / S3 | their front end (HOG parts) | "
              f"{' / '.join(f'{v:.1f}' for v in p['table2_walking_mm'])} | ~{p['seconds_per_image']:.0f} (incl. 2D) |",
              f"| paper A, Table 2 | HumanEva-I jogging S1 / S2 / S3 | their front end (HOG parts) | "
              f"{' / '.join(f'{v:.1f}' for v in p['table2_jogging_mm'])} | |",
              f"| paper A, sec. 4.2 text | HumanEva-I | their front end (HOG parts) | ~{p['raw_error_mm']:.0f} raw, "
              f"~{p['aligned_error_mm']:.0f} aligned | |"]
    for r in results:
        s = r.summary()
        if s["n"]:
            where = "held-out CMU, 16 views" if r.name.startswith("mocap") else s["test_set"].split(" (")[0] + \
                " renders"
            lines.append(f"| ours `{r.name}` | {where} | {r.short} | {_fmt(s['mpjpe_mm'])} abs., "
                         f"{_fmt(s['aligned_mm'])} aligned | {_fmt(s['seconds_total'], 3)} |")
    lines += ["", "Our test set differs from the paper's: HumanEva-I is not available here, so the numbers above "
              "are on CMU clips held out of training (" + ", ".join(data.HELD_OUT_CLIPS) + ") — either projected "
              "exactly into the 16 training views (level camera, 5 m, f = 1000 px) or rendered by PoseSynth "
              "(external pinhole cameras with elevation -5..25 deg and roll -5..5 deg, which the 3D stage's "
              "level-camera assumption does not model). The paper's Table 2 states its values are absolute "
              "errors, while its text gives ~200 mm raw and ~90 mm after rigid alignment; compare our aligned "
              "column with 75-100 mm. Paper A's ~60 s per image includes its 2D front end (HOG pictorial "
              "structures in MATLAB).", ""]
    return lines


def _md_per_body(results: Sequence[SettingResult]) -> list[str]:
    """Section "Rendered samples per body" (when there are rendered results)."""
    lines: list[str] = []
    groups = [row for r in results for row in r.per_group()]
    if groups:
        lines += ["## Rendered samples per body", "",
                  "The labels' joints are the rendered body's rig joints, whose proportions can differ from the "
                  "CMU skeletons the 3D stage was trained on (see the notes for the largest bone-length "
                  "differences), one cause of the gap between rendered and mocap settings.", "",
                  "| setting | body | n | MPJPE abs. (mm) | MPJPE aligned (mm) |", "|---|---|---|---|---|"]
        lines += [f"| {g['setting']} | {g['group']} | {g['n']} | {g['mpjpe_mm']:.1f} | {g['aligned_mm']:.1f} |"
                  for g in groups]
        lines.append("")
    return lines


def _md_per_view(results: Sequence[SettingResult]) -> list[str]:
    """Section "Per true view class" (when there are per-view results)."""
    lines: list[str] = []
    per_view = [row for r in results for row in r.per_view()]
    if per_view:
        lines += ["## Per true view class", "",
                  "View class v = camera azimuth v x 22.5 deg around the person (0 = in front, 90 = at the person's "
                  "left). Aligned MPJPE (mm) / share of images whose view class was estimated exactly.", ""]
        names = [r.name for r in results if r.per_view()]
        lines.append("| view | azimuth | " + " | ".join(names) + " |")
        lines.append("|---|---|" + "---|" * len(names))
        for v in range(results[0].n_views):
            cells = []
            for r in results:
                if not r.per_view():
                    continue
                row = next((x for x in r.per_view() if x["view"] == v), None)
                cells.append("-" if row is None else f"{row['aligned_mm']:.0f} / {row['view_exact']:.2f} "
                             f"(n={row['n']})")
            lines.append(f"| {v} | {v * 360.0 / results[0].n_views:.1f} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def _md_per_joint(results: Sequence[SettingResult]) -> list[str]:
    """Section "Per joint" (when a setting has results)."""
    lines: list[str] = []
    if any(r.n for r in results):
        lines += ["## Per joint", "", "![per-joint aligned MPJPE](per_joint.png)", "",
                  "| joint | " + " | ".join(r.name for r in results if r.n) + " |",
                  "|---|" + "---|" * sum(1 for r in results if r.n)]
        first = next(r for r in results if r.n)
        for j, name in enumerate(first.joint_names):
            lines.append(f"| {name} | " + " | ".join(f"{r.err_aligned[:, j].mean():.0f}" for r in results if r.n)
                         + " |")
        lines.append("")
    return lines


def _md_notes(results: Sequence[SettingResult], notes: Sequence[str]) -> list[str]:
    """Section "Notes": the given notes and the images without a result."""
    lines: list[str] = []
    fails = [(r.name, f) for r in results for f in r.failures]
    if notes or fails:
        lines += ["## Notes", ""]
        lines += [f"* {n}" for n in notes]
        for name, f in fails[:20]:
            lines.append(f"* `{name}` no result: {f}")
        if len(fails) > 20:
            lines.append(f"* ... and {len(fails) - 20} more images without a result")
        lines.append("")
    return lines


def report_markdown(results: Sequence[SettingResult], meta: dict[str, Any], notes: Sequence[str] = ()) -> str:
    """The text of ``report.md``."""
    lines = [*_md_summary(results, meta), "", *_md_paper(results), *_md_per_body(results), *_md_per_view(results),
             *_md_per_joint(results), *_md_notes(results, notes)]
    lines += ["Files: `results.csv` (one row per setting), `per_view.csv` (per true view class), `per_joint.png`.", ""]
    return "\n".join(lines)


def write_report(results: Sequence[SettingResult], out_dir: str | Path, meta: dict[str, Any],
                 notes: Sequence[str] = ()) -> list[Path]:
    """Write ``report.md``, ``results.csv``, ``per_view.csv`` and ``per_joint.png`` to ``out_dir`` (atomically)."""
    import cv2

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [
        _write_text(out / "results.csv", _csv_text([r.summary() for r in results], _CSV_FIELDS)),
        _write_text(out / "per_view.csv", _csv_text([row for r in results for row in r.per_view()], _VIEW_FIELDS)),
    ]
    chart = per_joint_chart(results)

    def write_png(tmp: Path) -> None:
        if not cv2.imwrite(str(tmp), chart[:, :, ::-1]):
            raise OSError(f"cannot write {tmp}")

    paths.append(atomic_write(out / "per_joint.png", write_png))
    paths.append(_write_text(out / "report.md", report_markdown(results, meta, notes)))
    return paths


__all__ = [
    "per_joint_chart", "report_markdown", "write_report"
]
