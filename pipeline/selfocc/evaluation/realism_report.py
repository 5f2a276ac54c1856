"""The realism report (markdown, CSV, a per-joint figure and a sheet of each arm's renders) from the
summary :func:`pipeline.selfocc.evaluation.realism.run` returns."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from datagen.core.files import atomic_write, atomic_write_text
from pipeline.common.metrics import GROUPS, HUMANEVA15
from pipeline.selfocc.evaluation.pck_tables import pck_table_markdown
from pipeline.selfocc.evaluation.realism import ARMS, PHOTO_SETS

MAIN_SET = "lspet"


def _pct(v: float | None) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100.0 * v:.1f}"


def _row(result: Mapping[str, Any], source: str) -> Mapping[str, Any] | None:
    return result["rows"].get(f"{source.upper()} PCK@0.2 torso")


def _total(result: Mapping[str, Any] | None, source: str) -> float:
    row = _row(result, source) if result else None
    return math.nan if row is None or row["total"] is None else float(row["total"])


def _entries(summary: Mapping[str, Any]) -> dict[str, Mapping[str, Any]]:
    entries = {ARMS.get(a, a): r for a, r in summary["arms"].items()}
    if summary.get("mediapipe"):
        entries["MediaPipe BlazePose (trained on real photos; reference)"] = summary["mediapipe"]
    return entries


def main_table(summary: Mapping[str, Any]) -> str:
    """One row per arm (and MediaPipe): LSP-extended PCK@0.2 per joint group and total, COCO and MPII totals."""
    head = ("| training renders | " + " | ".join(g.capitalize() for g in GROUPS)
            + " | **LSPET total** | COCO total | MPII total |")
    lines = [head, "|---|" + "---:|" * (len(GROUPS) + 3)]
    for name, r in _entries(summary).items():
        row = _row(r, MAIN_SET)
        groups = [_pct(row["groups"].get(g) if row else None) for g in GROUPS]
        lines.append(f"| {name} | " + " | ".join(groups) + f" | **{_pct(_total(r, MAIN_SET))}** | "
                     f"{_pct(_total(r, 'coco'))} | {_pct(_total(r, 'mpii'))} |")
    return "\n".join(lines) + "\n"


def goals(summary: Mapping[str, Any]) -> list[str]:
    """The issue's goals, each with its measured figure: (b) >= 2x (a); (b) within 20 PCK of MediaPipe."""
    arms, mp = summary["arms"], summary.get("mediapipe")
    lines = []
    if "a_plain" in arms and "b_full" in arms:
        for source, title in PHOTO_SETS:
            a, b = _total(arms["a_plain"], source), _total(arms["b_full"], source)
            ratio = b / a if a > 0 else math.nan
            met = "met" if ratio >= 2.0 else "not met" if a > 0 else "undefined: (a) scores 0"
            gap = (f"; MediaPipe {_pct(_total(mp, source))}, gap {100 * (_total(mp, source) - b):.1f} PCK "
                   f"({'within' if _total(mp, source) - b <= 0.2 else 'not within'} 20)") if mp else ""
            lines.append(f"* {title}: (a) {_pct(a)}, (b) {_pct(b)}: (b) / (a) = {ratio:.2f} "
                         f"(goal >= 2: {met}){gap}.")
    return lines


def per_joint_csv(summary: Mapping[str, Any]) -> str:
    """CSV: photo set, entry, metric, PCK per HumanEva-15 joint (fractions), total, persons."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["photos", "entry", *HUMANEVA15, *GROUPS, "total", "persons", "joints"])
    entries = {**summary["arms"], **({"mediapipe": summary["mediapipe"]} if summary.get("mediapipe") else {})}
    for name, r in entries.items():
        for source, _ in PHOTO_SETS:
            row = _row(r, source)
            if row is None:
                continue
            per = row["per_joint"]["per_joint"]
            w.writerow([source, name, *("" if per.get(j) is None else f"{per[j]:.4f}" for j in HUMANEVA15),
                        *("" if row["groups"].get(g) is None else f"{row['groups'][g]:.4f}" for g in GROUPS),
                        "" if row["total"] is None else f"{row['total']:.4f}",
                        row["n_persons"] - row["n_persons_no_norm"], sum(row["counts"].values())])
    return buf.getvalue()


def per_group_figure(summary: Mapping[str, Any], path: Path) -> Path:
    """Grouped bars: LSP-extended PCK@0.2 per joint group for every arm and MediaPipe (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    entries = _entries(summary)
    fig, ax = plt.subplots(figsize=(10, 4), dpi=100)
    width = 0.8 / max(1, len(entries))
    x = np.arange(len(GROUPS) + 1)
    for k, (name, r) in enumerate(entries.items()):
        row = _row(r, MAIN_SET)
        vals = [100 * (row["groups"].get(g) or 0.0) if row else 0.0 for g in GROUPS]
        vals.append(100 * float(np.nan_to_num(_total(r, MAIN_SET))))
        ax.bar(x + (k - (len(entries) - 1) / 2) * width, vals, width, label=name.split(" (")[0] if "MediaPipe" in name
               else name.split(":")[0])
    ax.set_xticks(x, [g.capitalize() for g in GROUPS] + ["Total"])
    ax.set_ylabel("PCK@0.2 (torso), %")
    ax.set_ylim(0, 100)
    ax.set_title("One part detector per arm of training renders, scored on the LSP-extended photos")
    ax.legend(fontsize=8, ncol=3, loc="upper right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png"))
    plt.close(fig)
    return path


def renders_sheet(out: Path, arms: list[str], path: Path, per_arm: int = 6, size: int = 128) -> Path:
    """A JPEG with one row per arm: its first ``per_arm`` renders (``size`` px tiles), the arm named."""
    import cv2

    rows = []
    for arm in arms:
        files = sorted((out / arm / "images").glob("*.png"))[:per_arm]
        tiles = [cv2.resize(cv2.imread(str(f)), (size, size), interpolation=cv2.INTER_AREA) for f in files]
        tiles += [np.zeros((size, size, 3), np.uint8)] * (per_arm - len(tiles))
        label = np.full((size, 150, 3), 255, np.uint8)
        for k, word in enumerate(arm.split("_")):
            cv2.putText(label, word, (6, 40 + 22 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
        rows.append(np.hstack([label, *tiles]))
    path.parent.mkdir(parents=True, exist_ok=True)
    _, buf = cv2.imencode(".jpg", np.vstack(rows), [cv2.IMWRITE_JPEG_QUALITY, 85])
    atomic_write(path, lambda tmp: Path(tmp).write_bytes(buf.tobytes()))
    return path


def write_report(summary: Mapping[str, Any], out: Path, report: Path, command: str) -> Path:
    """Write ``report`` (markdown) with ``report.stem``_per_joint.csv, _per_group.png and _renders.jpg next to it."""
    rec, size = summary["recipe"], summary["render_size"]
    stem = report.with_suffix("")
    figure = per_group_figure(summary, stem.parent / f"{stem.name}_per_group.png")
    sheet = renders_sheet(out, list(summary["arms"]), stem.parent / f"{stem.name}_renders.jpg")
    atomic_write_text(stem.parent / f"{stem.name}_per_joint.csv", per_joint_csv(summary))
    first = next(iter(summary["arms"].values()))
    counts = {src: (_row(first, src) or {}).get("n_persons", 0) for src, _ in PHOTO_SETS}
    main_row = _row(first, MAIN_SET) or {"n_persons": 0, "n_persons_no_norm": 0}
    scored = main_row["n_persons"] - main_row["n_persons_no_norm"]
    n_skipped = {src: sum(s["source"] == src for s in summary["skipped"]) for src, _ in PHOTO_SETS}
    sections = []
    for source, title in PHOTO_SETS:
        rows = {name: _row(r, source) for name, r in _entries(summary).items() if _row(r, source)}
        if rows:
            sections += [f"### {title}", "", pck_table_markdown(rows)]
    md = [
        "# Realism: does the new randomisation transfer to real photos?", "",
        f"Generated by `{command}` (about two hours on a 2-core CPU; every step resumes).", "",
        "One fixed 2D detector recipe — estimator A's part detector (ResNet-18 trunk trained from scratch, "
        "3 heatmap stages, 128 x 128 input crops, 32 x 32 heatmaps), the same augmentation, "
        f"{rec['steps']} Adam steps of batch {rec['batch_size']} (lr {rec['lr']}) on {rec['renders']} renders "
        f"({size['width']} x {size['height']}, {size['samples']} spp + denoising, render seed {rec['render_seed']}) "
        "— trained once per arm of renders, each arm differing only in what it randomises "
        "(`pipeline/selfocc/datasets/realism/*.toml`; same cameras, CMU training takes and bodies' kinds).", "",
        "Scored with the person box given (from the annotation: COCO box, MPII centre and scale, the LSP "
        "joints' box) as PCK@0.2 with the torso (thorax-pelvis) as the length, left and right pooled per "
        "joint group, Total = the mean of the groups. Photos: "
        + ", ".join(f"{title} {counts[src]} persons ({n_skipped[src]} skipped: fewer than 8 labelled joints)"
                    for src, title in PHOTO_SETS) + "; a person counts where its torso length is defined "
        f"(both shoulders and both hips labelled: the tables' persons column, {scored} of LSP-extended's). "
        "LSP-extended is the main figure.", "",
        "## Goals", "", *goals(summary), "",
        "How to read them: the COCO and MPII sets are small "
        f"({counts['coco']} and {counts['mpii']} persons: one joint group of one person moves their totals by "
        "several points), LSP-extended is the figure with weight. The recipe is deliberately fixed and small "
        "(a CPU budget): its ResNet-18 trunk starts from random weights (no ImageNet weights can be fetched "
        "here), so everything it knows about images comes from the renders; LSP-extended's athletes in "
        "acrobatic poses, at low resolution and JPEG quality, are far from both the CMU motions and the "
        "renders. MediaPipe, trained on real photos, is the ceiling on the same persons.", "",
        "## PCK@0.2 on LSP-extended (per joint group) and the other photo sets' totals", "",
        main_table(summary), f"![PCK per joint group on LSP-extended]({figure.name})", "",
        "## Every photo set", "", *sections,
        f"Per joint: `{stem.name}_per_joint.csv`.", "",
        "## The arms' renders (first six of each)", "", f"![renders of each arm]({sheet.name})", "",
    ]
    return atomic_write_text(report, "\n".join(md))
