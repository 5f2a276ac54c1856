"""How well a retarget kept the motion (bpy-free): segment angles, foot skating, pelvis height, pass thresholds."""

from __future__ import annotations

from typing import Any

import numpy as np

from datagen.retarget.transfer import _MIN_SEGMENT_M, Retargeted, _normalize, foot_joint

#: Limb segments measured by :func:`quality` (canonical joint pairs, both sides).
REPORT_SEGMENTS: dict[str, list[tuple[str, str]]] = {
    "upper_arm": [("l_shoulder", "l_elbow"), ("r_shoulder", "r_elbow")],
    "forearm": [("l_elbow", "l_wrist"), ("r_elbow", "r_wrist")],
    "thigh": [("l_hip", "l_knee"), ("r_hip", "r_knee")],
    "shin": [("l_knee", "l_ankle"), ("r_knee", "r_ankle")],
    "foot": [("l_ankle", "l_toe"), ("r_ankle", "r_toe")],
    "spine": [("pelvis", "spine_upper")],
    "neck": [("spine_upper", "head")],
}


# ----------------------------------------------------------------------------------------------- quality


def _angles_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a, b = _normalize(a), _normalize(b)
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)))


def foot_skating(names: list[str], P: np.ndarray, fps: float, grounded: np.ndarray | None = None,
                 contact_height: float = 0.05) -> tuple[float, np.ndarray]:
    """Mean horizontal speed (m/s) of the feet while grounded, and the grounded mask (F-1, 2).

    A foot (its toe joint, see :func:`foot_joint`) is grounded between two frames when it is within
    ``contact_height`` metres of the clip's lowest foot point at both; pass ``grounded`` to reuse
    another clip's mask.
    """
    toe = foot_joint(names)
    toes = P[:, [names.index(f"l_{toe}"), names.index(f"r_{toe}")]]
    if grounded is None:
        floor = toes[..., 2].min()
        low = toes[..., 2] < floor + contact_height
        grounded = low[1:] & low[:-1]
    speed = np.linalg.norm(np.diff(toes[..., :2], axis=0), axis=-1) * fps
    return (float(speed[grounded].mean()) if grounded.any() else 0.0), grounded


def quality(result: Retargeted, heads: np.ndarray | None = None, tails: np.ndarray | None = None) -> dict[str, Any]:
    """Measured retarget quality: per-segment direction error, foot skating, pelvis height.

    ``heads``/``tails`` (F, B, 3, world) are the posed bone ends to judge, e.g. read back from
    Blender after baking; default: ours. Foot skating is compared at the same frames (where the
    source foot is grounded), with the rig's speed divided by the leg-length ratio.
    """
    src_names, src = result.canonical_names, result.source_canonical
    tgt_names, tgt = result.target_canonical(heads, tails)
    segments: dict[str, dict[str, float]] = {}
    for seg, pairs in REPORT_SEGMENTS.items():
        errs = []
        for a, b in pairs:
            if b not in tgt_names and b.endswith("_toe"):  # rigs with no toe bone: ankle -> toe tip
                b = f"{b}_tip"
            if a in tgt_names and b in tgt_names:
                ds = src[:, src_names.index(b)] - src[:, src_names.index(a)]
                dt = tgt[:, tgt_names.index(b)] - tgt[:, tgt_names.index(a)]
                ok = np.linalg.norm(ds, axis=1) > _MIN_SEGMENT_M
                errs.append(_angles_deg(ds[ok], dt[ok]))
        if errs:
            e = np.concatenate(errs)
            segments[seg] = {"mean_deg": float(e.mean()), "p99_deg": float(np.percentile(e, 99)),
                             "max_deg": float(e.max())}
    common = [n for n in src_names if n in tgt_names]
    src_skate, grounded = foot_skating(common, src[:, [src_names.index(n) for n in common]], result.fps)
    tgt_skate, _ = foot_skating(common, tgt[:, [tgt_names.index(n) for n in common]], result.fps,
                                grounded=grounded)
    pelvis_s = src[:, src_names.index("pelvis"), 2] * result.scale_ratio
    pelvis_t = tgt[:, tgt_names.index("pelvis"), 2]
    height_err = np.abs(pelvis_t - pelvis_s) / np.maximum(np.abs(pelvis_s), 1e-6)
    return {
        "frames": int(result.num_frames),
        "scale_ratio": result.scale_ratio,
        "segments": segments,
        "foot_skating_source_mps": src_skate,
        "foot_skating_target_mps": tgt_skate / result.scale_ratio,
        "foot_skating_ratio": (tgt_skate / result.scale_ratio) / src_skate if src_skate > 0 else 1.0,
        "pelvis_height_rel_error_max": float(height_err.max()),
    }


#: Thresholds of the issue, checked by :func:`check_quality` and the tests.
THRESHOLDS = {"mean_deg": 3.0, "p99_deg": 10.0, "foot_skating_ratio": 1.2, "pelvis_height_rel_error": 0.02}


def check_quality(report: dict[str, Any]) -> list[str]:
    """Problems with a :func:`quality` report against :data:`THRESHOLDS` (empty when it passes)."""
    problems = []
    for seg, s in report["segments"].items():
        if s["mean_deg"] >= THRESHOLDS["mean_deg"]:
            problems.append(f"{seg}: mean direction error {s['mean_deg']:.2f} deg >= {THRESHOLDS['mean_deg']}")
        if s["p99_deg"] >= THRESHOLDS["p99_deg"]:
            problems.append(f"{seg}: 99th percentile {s['p99_deg']:.2f} deg >= {THRESHOLDS['p99_deg']}")
    if report["foot_skating_ratio"] > THRESHOLDS["foot_skating_ratio"]:
        problems.append(f"foot skating {report['foot_skating_ratio']:.2f} x the source's")
    if report["pelvis_height_rel_error_max"] > THRESHOLDS["pelvis_height_rel_error"]:
        problems.append(f"pelvis height off by {100 * report['pelvis_height_rel_error_max']:.1f} %")
    return problems


def format_report(report: dict[str, Any]) -> str:
    """A plain-text table of a quality report."""
    lines = [f"{report['clip']} -> {report['body']}: {report['frames']} frames, leg-length ratio "
             f"{report['scale_ratio']:.3f}",
             f"  {'segment':<10} {'mean':>7} {'p99':>7} {'max':>7}   (degrees; thresholds mean < "
             f"{THRESHOLDS['mean_deg']:g}, p99 < {THRESHOLDS['p99_deg']:g})"]
    for seg in REPORT_SEGMENTS:
        s = report["segments"].get(seg)
        if s:
            lines.append(f"  {seg:<10} {s['mean_deg']:7.3f} {s['p99_deg']:7.3f} {s['max_deg']:7.3f}")
    lines.append(f"  foot skating {report['foot_skating_target_mps']:.3f} m/s (normalised) vs source "
                 f"{report['foot_skating_source_mps']:.3f} m/s: ratio {report['foot_skating_ratio']:.3f} "
                 f"(threshold {THRESHOLDS['foot_skating_ratio']:g})")
    lines.append(f"  pelvis height error max {100 * report['pelvis_height_rel_error_max']:.3f} % "
                 f"(threshold {100 * THRESHOLDS['pelvis_height_rel_error']:g} %)")
    lines.append(f"  Blender's evaluated pose vs our FK: {1e3 * report['blender_vs_ours_max_m']:.4f} mm max")
    problems = check_quality(report)
    lines.append("  PASS" if not problems else "  FAIL: " + "; ".join(problems))
    return "\n".join(lines)
