"""Rendered sequences (bpy-free): the ``[sequence]`` config section, sample indices and per-frame plans.

With ``sequence.length = L > 1`` a dataset is made of sequences of L consecutive rendered frames of one
mocap take, ``sequence.step`` mocap frames apart. Sample (frame) index ``i`` is frame ``k = i % L`` of
sequence ``q = i // L``; ``--num`` counts frames and must be a multiple of L. Every frame keeps its own
label (id :func:`~datagen.dataset.sampling.sample_id` of ``i``), which records
``sequence = {id, index, frame_in_sequence, length, step}``; sequence ``q``'s preview video is
``OUT/sequences/SEQID.mp4`` (:func:`sequence_id`).

The plan of frame ``k`` of sequence ``q`` (:func:`plan_frame`) is the plan of sample ``q * L``
(:func:`~datagen.dataset.sampling.plan_sample`: clip, body, appearance, lights, world, camera
intrinsics, sensor effects) with:

* the mocap frame ``start + k * step``, where ``start`` is drawn from stream 7 of the sequence's seed
  so that the whole sequence fits in the clip (a clip too short for it ends on its last frame);
* its own seed ``sample_seed(global seed, i)`` (Cycles' and the sensor noise's), so frames differ in
  noise only;
* the camera pose of time ``t = k * step / fps`` seconds (:func:`frame_pose`): an egocentric mount's
  jitter is the sequence's fixed offset plus a slow drift (a sum of two sines per axis, amplitudes
  ``sequence.drift_deg`` / ``drift_m``, frequencies ``drift_hz``, drawn per sequence from stream 7); an
  external camera is fixed where frame 0's body puts it, or (``camera_motion = "smooth"``) orbits,
  dollies and rises at constant rates drawn per sequence around frame 0's target
  (:func:`external_sequence_camera`).

With ``length = 1`` (the default) nothing changes: sample ``i`` is ``plan_sample(..., i)``.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import numpy as np

from datagen.dataset.rigs import external_camera
from datagen.dataset.sampling import clip_frames, plan_sample, sample_id, sample_seed

#: Every key of ``[sequence]`` with its default (independent samples).
SEQUENCE_DEFAULTS: dict[str, Any] = {
    "length": 1,                  # rendered frames per sequence; 1 = independent samples
    "step": 1,                    # mocap frames between consecutive rendered frames
    "camera_motion": "fixed",     # external rig: fixed | smooth (orbit, dolly, rise at per-sequence rates)
    "orbit_deg_s": [-15.0, 15.0],  # smooth: azimuth rate range, degrees per second
    "dolly_m_s": [-0.15, 0.15],   # smooth: distance rate range, metres per second
    "rise_deg_s": [-2.0, 2.0],    # smooth: elevation rate range, degrees per second
    "drift_deg": 0.0,             # egocentric: mount drift amplitude per axis (degrees), on top of the jitter
    "drift_m": 0.0,               # egocentric: mount drift amplitude per axis (metres)
    "drift_hz": [0.1, 0.5],       # egocentric: frequency range of the drift's sines (Hz)
}

#: The random stream of a sequence's own draws (streams 1-6 of a sample's seed are taken).
SEQUENCE_STREAM = 7
#: Closest an orbiting external camera gets to its target (metres).
MIN_DISTANCE_M = 0.5


def check_sequence(spec: Any, path: str, error: type[Exception]) -> dict[str, Any]:
    """The ``[sequence]`` table merged with :data:`SEQUENCE_DEFAULTS`, checked; raises ``error`` naming the key."""
    if not isinstance(spec, dict):
        raise error(f"{path}: [sequence] must be a table")
    unknown = sorted(set(spec) - set(SEQUENCE_DEFAULTS))
    if unknown:
        raise error(f"{path}: unknown key sequence.{unknown[0]}; valid keys in [sequence]: "
                    f"{', '.join(SEQUENCE_DEFAULTS)}")
    out = {**copy.deepcopy(SEQUENCE_DEFAULTS), **spec}
    for key in ("length", "step"):
        v = out[key]
        if not isinstance(v, int) or isinstance(v, bool) or not 1 <= v <= 100000:
            raise error(f"{path}: sequence.{key} must be a positive integer, got {v!r}")
    if out["camera_motion"] not in ("fixed", "smooth"):
        raise error(f"{path}: sequence.camera_motion must be 'fixed' or 'smooth', got {out['camera_motion']!r}")
    for key in ("orbit_deg_s", "dolly_m_s", "rise_deg_s", "drift_hz"):
        v = out[key]
        if (not isinstance(v, list) or len(v) != 2 or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in v) or v[0] > v[1]):
            raise error(f"{path}: sequence.{key} must be a [low, high] pair of numbers, got {v!r}")
    if out["drift_hz"][0] < 0:
        raise error(f"{path}: sequence.drift_hz must be non-negative, got {out['drift_hz']!r}")
    for key in ("drift_deg", "drift_m"):
        v = out[key]
        if not isinstance(v, (int, float)) or isinstance(v, bool) or v < 0:
            raise error(f"{path}: sequence.{key} must be a non-negative number, got {v!r}")
    return out


def sequence_length(cfg: dict[str, Any]) -> int:
    """Frames per sequence of a config (1: independent samples)."""
    return int(cfg.get("sequence", SEQUENCE_DEFAULTS)["length"])


def sequence_id(q: int) -> str:
    """Name of sequence ``q`` (its preview is ``OUT/sequences/NAME.mp4``)."""
    return f"seq{q:06d}"


def sequence_indices(q: int, length: int) -> list[int]:
    """Sample (frame) indices of sequence ``q``: ``q * L .. q * L + L - 1``."""
    return list(range(q * length, (q + 1) * length))


def sequence_of(index: int, length: int) -> tuple[int, int]:
    """(sequence, frame in sequence) of sample index ``index``."""
    return index // length, index % length


def video_path(out: Path, q: int) -> Path:
    """The preview video of sequence ``q`` in dataset ``out``."""
    return Path(out) / "sequences" / f"{sequence_id(q)}.mp4"


def _uniform(rng: np.random.Generator, pair: list[float]) -> float:
    return float(rng.uniform(pair[0], pair[1]))


def plan_sequence(cfg: dict[str, Any], clips: list[Path], global_seed: int, q: int) -> dict[str, Any]:
    """What all frames of sequence ``q`` share: the plan of sample ``q * L`` plus ``"sequence"`` =
    {``start``: first mocap frame, ``fps``: the clip's frames per second, ``camera``: the smooth camera's
    rates (radians or metres per second), ``drift``: the mount drift's sines}."""
    from datagen.dataset.sampling import load_motion

    spec = cfg["sequence"]
    L, step = int(spec["length"]), int(spec["step"])
    base = plan_sample(cfg, clips, global_seed, q * L)
    rng = np.random.default_rng([int(base["seed"]), SEQUENCE_STREAM])
    n, skip = clip_frames(base["clip"])
    span = (L - 1) * step
    last_start = max(skip, n - 1 - span)
    candidates = np.arange(skip, last_start + 1, int(cfg["motion"]["frame_step"]))
    start = int(candidates[rng.integers(len(candidates))])
    camera = {"motion": spec["camera_motion"],
              "orbit_rad_s": math.radians(_uniform(rng, spec["orbit_deg_s"])),
              "dolly_m_s": _uniform(rng, spec["dolly_m_s"]),
              "rise_rad_s": math.radians(_uniform(rng, spec["rise_deg_s"]))}
    drift = {"freq_hz": rng.uniform(spec["drift_hz"][0], spec["drift_hz"][1], (2, 6)).tolist(),
             "phase": rng.uniform(0.0, 2 * math.pi, (2, 6)).tolist(),
             "weight": rng.uniform(0.3, 1.0, (2, 6)).tolist(),
             "rot_rad": math.radians(float(spec["drift_deg"])), "shift_m": float(spec["drift_m"])}
    base["sequence"] = {"index": q, "id": sequence_id(q), "length": L, "step": step, "start": start,
                        "fps": float(load_motion(base["clip"]).fps), "num_clip_frames": n,
                        "camera": camera, "drift": drift}
    return base


def mount_drift(drift: dict[str, Any], t: float) -> tuple[np.ndarray, np.ndarray]:
    """(rotation (3,) radians, shift (3,) metres) of the mount drift at ``t`` seconds: per axis
    ``A * (w1 sin(2 pi f1 t + p1) + w2 sin(2 pi f2 t + p2)) / (w1 + w2)``, so ``|drift| <= A`` and its rate
    is at most ``2 pi A max(f)`` per second."""
    f, p, w = (np.asarray(drift[k], dtype=np.float64) for k in ("freq_hz", "phase", "weight"))
    values = (w * np.sin(2 * math.pi * f * t + p)).sum(axis=0) / w.sum(axis=0)  # (6,) in [-1, 1]
    return values[:3] * float(drift["rot_rad"]), values[3:] * float(drift["shift_m"])


def frame_pose(seq_plan: dict[str, Any], k: int) -> dict[str, Any]:
    """The camera pose entry of frame ``k`` (see the module docstring); external poses carry
    ``"sequence_camera"`` = {motion, t_s, rates} for :func:`external_sequence_camera`."""
    s = seq_plan["sequence"]
    t = k * s["step"] / s["fps"]
    pose = copy.deepcopy(seq_plan["pose"])
    if seq_plan["rig"] == "egocentric":
        rot, shift = mount_drift(s["drift"], t)
        pose["jitter_rot"] = (np.asarray(pose["jitter_rot"]) + rot).tolist()
        pose["jitter_shift_m"] = (np.asarray(pose["jitter_shift_m"]) + shift).tolist()
    else:
        pose["sequence_camera"] = {**s["camera"], "t_s": t}
    return pose


def plan_frame(seq_plan: dict[str, Any], global_seed: int, k: int) -> dict[str, Any]:
    """The plan of frame ``k`` of the sequence ``seq_plan`` (:func:`plan_sequence`)."""
    s = seq_plan["sequence"]
    index = s["index"] * s["length"] + k
    plan = copy.deepcopy(seq_plan)
    plan.update(index=index, id=sample_id(index), seed=sample_seed(global_seed, index),
                frame=min(s["start"] + k * s["step"], s["num_clip_frames"] - 1), pose=frame_pose(seq_plan, k))
    if "seed" in (plan.get("sensor") or {}).get("params", {}):
        plan["sensor"]["params"]["seed"] = int(plan["seed"] % (1 << 31))
    plan["sequence"] = {**s, "frame_in_sequence": k}
    return plan


def label_fields(plan: dict[str, Any]) -> dict[str, Any]:
    """The label's ``sequence`` field of a frame plan: {id, index, frame_in_sequence, length, step}."""
    s = plan["sequence"]
    return {"id": s["id"], "index": int(s["index"]), "frame_in_sequence": int(s["frame_in_sequence"]),
            "length": int(s["length"]), "step": int(s["step"])}


def external_sequence_camera(pose: dict[str, Any], target: np.ndarray, facing: np.ndarray) -> np.ndarray:
    """OpenCV world-to-camera of an external sequence frame: ``target`` and ``facing`` are frame 0's
    (world metres, a horizontal unit vector); a ``"smooth"`` camera's azimuth, distance and elevation
    move at the sequence's rates over ``t_s`` seconds (distance at least :data:`MIN_DISTANCE_M`)."""
    cam = pose["sequence_camera"]
    t = float(cam["t_s"]) if cam["motion"] == "smooth" else 0.0
    elevation = float(np.clip(pose["elevation"] + cam["rise_rad_s"] * t, -math.radians(89), math.radians(89)))
    return external_camera(np.asarray(target) + np.asarray(pose["target_offset_m"]), facing,
                           pose["azimuth"] + cam["orbit_rad_s"] * t, elevation,
                           max(MIN_DISTANCE_M, pose["distance_m"] + cam["dolly_m_s"] * t), pose["roll"])


def shard_sequences(num: int, length: int, shard: tuple[int, int]) -> list[int]:
    """Frame indices of shard ``I`` of ``N`` when ``num`` frames make sequences of ``length``: the frames of
    every sequence ``q`` with ``q % N == I`` (a sequence never spans two shards)."""
    i, n = shard
    return [k for q in range(i, num // length, n) for k in sequence_indices(q, length)]
