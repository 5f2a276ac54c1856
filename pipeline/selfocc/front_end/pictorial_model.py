"""The tree model of estimator A's pictorial structures: HumanEva-15 tree, quadratic springs fitted on joints.

Inference on it (max-sum, self-occlusion step) is :mod:`pipeline.selfocc.front_end.pictorial`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

# --------------------------------------------------------------------------- tree model


def humaneva15_tree() -> tuple[list[str], list[int]]:
    """Joint names and parent indices of ``datagen/mocap/skeletons/humaneva15.json`` (root: pelvis, -1)."""
    from datagen.mocap import load_target

    t = load_target("humaneva15")
    return list(t.joint_names), list(t.parents)


def _check_parents(parents: Sequence[int]) -> tuple[int, ...]:
    p = tuple(int(x) for x in parents)
    n = len(p)
    if n < 1:
        raise ValueError("parents must name at least one joint")
    roots = [i for i, x in enumerate(p) if x < 0]
    if len(roots) != 1:
        raise ValueError(f"parents must have exactly one root (-1), got {len(roots)}: {p}")
    for i, x in enumerate(p):
        if x >= n or x == i:
            raise ValueError(f"parents[{i}] = {x} is not a valid parent index for {n} joints")
    for i in range(n):
        steps, j = 0, i
        while p[j] >= 0:
            j = p[j]
            steps += 1
            if steps > n:
                raise ValueError(f"parents contain a cycle through joint {i}: {p}")
    return p


@dataclass(eq=False)
class PictorialModel:
    """A tree of quadratic springs over the parts, in map cells.

    Attributes:
        parents: (J,) parent index of each joint, ``-1`` for the single root.
        mean: (J, 2) float64, mean offset child - parent ``(mx, my)`` (cells) of the spring that
            ends at each joint; the root's row is unused and stored as 0.
        precision: (J, 2) float64, that spring's precisions ``(wx, wy) >= 0`` (1/cell^2,
            ``w = 1 / (2 var)``); the root's row is unused and stored as 0.
        joint_names: (J,) unique names (default ``joint0 ..``).
    """

    parents: tuple[int, ...]
    mean: np.ndarray
    precision: np.ndarray
    joint_names: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        self.parents = _check_parents(self.parents)
        J = len(self.parents)
        mean = np.array(self.mean, dtype=np.float64)
        prec = np.array(self.precision, dtype=np.float64)
        if mean.shape != (J, 2):
            raise ValueError(f"mean must have shape ({J}, 2), got {mean.shape}")
        if prec.shape != (J, 2):
            raise ValueError(f"precision must have shape ({J}, 2), got {prec.shape}")
        if not np.all(np.isfinite(mean)):
            raise ValueError("mean must be finite")
        if not np.all(np.isfinite(prec)) or (prec < 0).any():
            raise ValueError("precision must be finite and >= 0")
        mean[self.root] = 0.0
        prec[self.root] = 0.0
        self.mean, self.precision = mean, prec
        names = tuple(str(s) for s in self.joint_names) or tuple(f"joint{i}" for i in range(J))
        if len(names) != J:
            raise ValueError(f"joint_names must have {J} entries, got {len(names)}")
        if len(set(names)) != J:
            raise ValueError(f"joint_names must be unique, got {names}")
        self.joint_names = names

    @property
    def n_joints(self) -> int:
        """Number of parts ``J``."""
        return len(self.parents)

    @property
    def root(self) -> int:
        """Index of the root part."""
        return self.parents.index(-1)

    @property
    def depth(self) -> np.ndarray:
        """(J,) int64, number of edges from the root."""
        d = np.zeros(self.n_joints, dtype=np.int64)
        for i in range(self.n_joints):
            j = i
            while self.parents[j] >= 0:
                j = self.parents[j]
                d[i] += 1
        return d

    def adjacent(self, i: int, j: int) -> bool:
        """True when parts ``i`` and ``j`` share a spring (one is the other's parent)."""
        return self.parents[i] == j or self.parents[j] == i

    def index(self, joint: int | str) -> int:
        """Index of a joint given by index or name."""
        if isinstance(joint, str):
            if joint not in self.joint_names:
                raise ValueError(f"unknown joint name {joint!r}; known: {', '.join(self.joint_names)}")
            return self.joint_names.index(joint)
        i = int(joint)
        if not 0 <= i < self.n_joints:
            raise ValueError(f"joint index {i} out of range 0..{self.n_joints - 1}")
        return i

    def subtree(self, joints: Sequence[int | str]) -> PictorialModel:
        """The model restricted to ``joints`` (indices or names; the new order is the given order).

        The joints must form one connected sub-tree: exactly one of them has its parent outside
        the set (it becomes the root); every other keeps its spring to its parent.
        """
        idx = [self.index(j) for j in joints]
        if not idx or len(set(idx)) != len(idx):
            raise ValueError(f"joints must be a non-empty list without repeats, got {list(joints)}")
        pos = {j: k for k, j in enumerate(idx)}
        parents = [pos.get(self.parents[j], -1) for j in idx]
        if sum(p < 0 for p in parents) != 1:
            raise ValueError(f"joints {list(joints)} do not form one connected sub-tree of the model")
        return PictorialModel(
            parents=tuple(parents),
            mean=self.mean[idx],
            precision=self.precision[idx],
            joint_names=tuple(self.joint_names[j] for j in idx),
        )

    @classmethod
    def fit(
        cls,
        joints: np.ndarray,
        visible: np.ndarray | None = None,
        min_var: float = 0.25,
        *,
        parents: Sequence[int] | None = None,
        joint_names: Sequence[str] | None = None,
    ) -> PictorialModel:
        """Gaussian maximum-likelihood springs from example poses.

        Per edge (parent a, child c), over the samples where both ends are visible and finite:
        mean offset ``m = mean(x_c - x_a)`` (cells), ML variance per axis ``var = mean((d - m)^2)``
        clamped below at ``min_var`` (cells^2), precision ``w = 1 / (2 var)``.

        Args:
            joints: (N, J, 2) joint locations in map cells ``(x, y)``.
            visible: (N, J) bool, or None (all visible); invisible joints are ignored.
            min_var: lower bound of each variance, cells^2 (> 0; default a quarter cell^2).
            parents, joint_names: the tree; default the HumanEva-15 tree (:func:`humaneva15_tree`).

        Raises:
            ValueError: bad shapes or values (naming the argument), or an edge with fewer than two
                usable samples (naming the edge).
        """
        if parents is None:
            names15, parents = humaneva15_tree()
            joint_names = names15 if joint_names is None else joint_names
        par = _check_parents(parents)
        J = len(par)
        x = np.asarray(joints, dtype=np.float64)
        if x.ndim != 3 or x.shape[1:] != (J, 2):
            raise ValueError(f"joints must have shape (N, {J}, 2), got {x.shape}")
        if visible is None:
            vis = np.ones(x.shape[:2], dtype=bool)
        else:
            vis = np.asarray(visible)
            if vis.shape != x.shape[:2]:
                raise ValueError(f"visible must have shape {x.shape[:2]}, got {vis.shape}")
            vis = vis.astype(bool)
        mv = float(min_var)
        if not np.isfinite(mv) or mv <= 0:
            raise ValueError(f"min_var must be a finite number > 0, got {min_var!r}")
        names = tuple(joint_names) if joint_names is not None else tuple(f"joint{i}" for i in range(J))
        if len(names) != J:
            raise ValueError(f"joint_names must have {J} entries, got {len(names)}")
        vis = vis & np.isfinite(x).all(axis=2)
        mean = np.zeros((J, 2))
        prec = np.zeros((J, 2))
        for c, a in enumerate(par):
            if a < 0:
                continue
            ok = vis[:, c] & vis[:, a]
            if ok.sum() < 2:
                raise ValueError(
                    f"edge {names[a]} -> {names[c]} has {int(ok.sum())} usable samples in joints/visible; need >= 2"
                )
            d = x[ok, c] - x[ok, a]
            mean[c] = d.mean(axis=0)
            var = np.maximum(((d - mean[c]) ** 2).mean(axis=0), mv)
            prec[c] = 1.0 / (2.0 * var)
        return cls(parents=par, mean=mean, precision=prec, joint_names=names)

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Plain arrays for ``np.savez``: ``parents`` (J,) int64, ``mean`` / ``precision`` (J, 2)
        float64, ``joint_names`` (J,) unicode (loads without pickle)."""
        return {
            "parents": np.asarray(self.parents, dtype=np.int64),
            "mean": self.mean.copy(),
            "precision": self.precision.copy(),
            "joint_names": np.asarray(self.joint_names, dtype=np.str_),
        }

    @classmethod
    def from_arrays(cls, d: Mapping[str, np.ndarray]) -> PictorialModel:
        """Inverse of :meth:`to_arrays` (also takes an ``np.load`` result); errors name the field."""
        for key in ("parents", "mean", "precision"):
            if key not in d:
                raise ValueError(f"pictorial model arrays lack the field {key!r}")
        parents = np.asarray(d["parents"])
        if (
            parents.ndim != 1
            or not np.issubdtype(parents.dtype, np.number)
            or not np.all(np.isfinite(parents))
            or np.any(parents != np.round(parents))
        ):
            raise ValueError(f"parents must be a 1-D array of integers, got {parents!r}")
        names = tuple(str(s) for s in np.asarray(d["joint_names"]).tolist()) if "joint_names" in d else ()
        return cls(
            parents=tuple(int(p) for p in parents),
            mean=np.asarray(d["mean"], dtype=np.float64),
            precision=np.asarray(d["precision"], dtype=np.float64),
            joint_names=names,
        )

    def value(self, unaries: np.ndarray, joints: np.ndarray, unary_weight: float = 1.0) -> float:
        """Objective ``S`` of one configuration.

        Args:
            unaries: (J, h, w) maps.
            joints: (J, 2) integer cells ``(x, y)``.
            unary_weight: factor ``u`` on the unaries.
        """
        p = np.asarray(joints).astype(np.int64)
        total = float(unary_weight) * float(unaries[np.arange(self.n_joints), p[:, 1], p[:, 0]].sum())
        for c, a in enumerate(self.parents):
            if a >= 0:
                d = p[c] - p[a] - self.mean[c]
                total -= float(self.precision[c] @ (d * d))
        return total
