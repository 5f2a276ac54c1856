"""Result type shared by estimator A's 2D front ends (part detector, MediaPipe).

Every front end returns one :class:`Detection2D` per person, in the HumanEva-15 joint order of
``datagen/mocap/skeletons/humaneva15.json`` (pelvis, thorax, head, l_shoulder, l_elbow, l_wrist,
r_shoulder, r_elbow, r_wrist, l_hip, l_knee, l_ankle, r_hip, r_knee, r_ankle). Pixels are in the
OpenCV convention of the *full* input image: x right, y down, (0, 0) is the centre of the
top-left pixel.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Number of joints of estimator A's joint set (HumanEva-15).
NUM_JOINTS = 15

#: Front-end names a :class:`Detection2D` may carry.
FRONT_ENDS = ("parts", "parts+selfocc", "mediapipe")


@dataclass
class Detection2D:
    """One person's 2D pose from a front end of estimator A.

    Attributes:
        joints_2d: (15, 2) float64, pixels of the full image (OpenCV convention), HumanEva-15
            order. A joint the front end could not place is NaN.
        scores: (15,) float64 in [0, 1], per-joint confidence (front-end specific: part
            detector posterior, MediaPipe landmark visibility).
        box: (x0, y0, x1, y1) float pixels of the full image, the person box the front end
            worked in (the given box, or one derived from the joints).
        front_end: one of :data:`FRONT_ENDS`.
        occluded: (15,) bool, joints the front end reasons are self-occluded (all False for
            front ends without occlusion reasoning, e.g. MediaPipe).
        low_confidence: True when the front end flags the whole detection as unreliable.
        reason: free text explaining ``low_confidence`` (empty when not flagged).
    """

    joints_2d: np.ndarray
    scores: np.ndarray
    box: tuple[float, float, float, float]
    front_end: str
    occluded: np.ndarray = field(default_factory=lambda: np.zeros(NUM_JOINTS, dtype=bool))
    low_confidence: bool = False
    reason: str = ""

    def __post_init__(self) -> None:
        self.joints_2d = np.asarray(self.joints_2d, dtype=np.float64)
        self.scores = np.asarray(self.scores, dtype=np.float64)
        self.occluded = np.asarray(self.occluded, dtype=bool)
        if self.joints_2d.shape != (NUM_JOINTS, 2):
            raise ValueError(f"Detection2D.joints_2d must be ({NUM_JOINTS}, 2), got {self.joints_2d.shape}")
        if self.scores.shape != (NUM_JOINTS,):
            raise ValueError(f"Detection2D.scores must be ({NUM_JOINTS},), got {self.scores.shape}")
        if self.occluded.shape != (NUM_JOINTS,):
            raise ValueError(f"Detection2D.occluded must be ({NUM_JOINTS},), got {self.occluded.shape}")
        finite = self.scores[np.isfinite(self.scores)]
        if finite.size and (finite.min() < 0.0 or finite.max() > 1.0):
            raise ValueError(f"Detection2D.scores must lie in [0, 1], got [{finite.min()}, {finite.max()}]")
        if len(self.box) != 4:
            raise ValueError(f"Detection2D.box must be (x0, y0, x1, y1), got {self.box!r}")
        self.box = tuple(float(v) for v in self.box)  # type: ignore[assignment]
        if self.front_end not in FRONT_ENDS:
            raise ValueError(f"Detection2D.front_end must be one of {FRONT_ENDS}, got {self.front_end!r}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict (lists of floats; NaN joints become ``None``)."""
        joints = [[None if not np.isfinite(v) else float(v) for v in row] for row in self.joints_2d]
        return {
            "joints_2d": joints,
            "scores": [None if not np.isfinite(s) else float(s) for s in self.scores],
            "box": [float(v) for v in self.box],
            "front_end": self.front_end,
            "occluded": [bool(o) for o in self.occluded],
            "low_confidence": bool(self.low_confidence),
            "reason": self.reason,
        }
