"""Safe model files of estimator A's 3D stage: a fitted :class:`~pipeline.selfocc.stage3d.estimator.SelfOcc3D` on disk.

    from pipeline.selfocc.stage3d.model_io import save_stage3d, load_stage3d
    save_stage3d(model, "models/selfocc", training={"clips": [...], "frames_per_clip": 100, "seed": 0})
    model = load_stage3d("models/selfocc")          # estimates identical to the saved model's

Two files in the model folder, each written atomically (temporary file + rename):

* ``stage3d.npz`` — numeric arrays only (``np.savez_compressed``; read back with
  ``np.load(allow_pickle=False)``, so a file cannot run code). Keys (``V`` views, ``J`` joints,
  ``B`` bones, ``D = 3B`` feature size, ``K`` mixtures over all classes, ``M`` twin GPs, ``T``
  distinct TGP training tables of ``N`` rows):

  ``bones (B, 2)`` int, ``root ()`` int, ``base (V, B)`` / ``global_base (B,)`` base skeletons
  (base units), ``model_lengths (B,)`` metres (the 3D model), ``limits_occupancy (B, E, A)`` bool
  (bone-angle limits), ``gmm_n_components (V,)`` int, ``gmm_log_priors (V,)``, ``gmm_weights (K,)``,
  ``gmm_means (K, D)``, ``gmm_covariances`` (``(K, D)`` diag or ``(K, D, D)`` full),
  ``tgp_table (T, N, D)`` (normalised skeletons; the cascade's models share them: the inputs of
  ``v -> v + 1`` and ``v -> v - 1`` are the same view), ``tgp_index (M, 4)`` int
  ``[view, direction, input table, output table]``, ``tgp_widths (M, 2)`` (input, output kernel
  widths, feature units), ``tgp_x_mean (M, D)``, ``tgp_y_mean (M, D)``, ``tgp_ridge_W (M, D, D)``.

* ``stage3d.json`` — ``format``, ``version``, the :class:`~pipeline.selfocc.stage3d.estimator.SelfOcc3DConfig`,
  ``joint_names``, the twin GPs' hyperparameters, the route, ``sizes`` (the numbers above),
  ``training`` (clips, frames per clip, seed, ... as given by the trainer), ``npz_file`` and
  ``npz_sha256`` (SHA-256 of the npz), ``created`` (UTC).

The JSON is written last, so a folder whose JSON names the npz's hash is complete. Any problem
on loading — a missing, truncated or corrupt file, a missing array, a wrong shape or dtype, a
format or version this code does not read, a JSON that does not describe the npz next to it —
raises :class:`ModelFileError` naming the file and the field.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
import zipfile
import zlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from datagen.core.files import atomic_write, atomic_write_json
from pipeline.selfocc.stage3d.estimator import SelfOcc3D, SelfOcc3DConfig
from pipeline.selfocc.stage3d.lift import BoneAngleLimits
from pipeline.selfocc.stage3d.twin_gp import CascadedTGP, TwinGP
from pipeline.selfocc.stage3d.view_classifier import GaussianMixture, ViewClassifier

#: Value of the JSON ``format`` field.
FORMAT = "posesynth-selfocc-stage3d"
#: Version written; :func:`load_stage3d` reads only this one.
VERSION = 1
#: File names inside the model folder.
NPZ_NAME = "stage3d.npz"
JSON_NAME = "stage3d.json"

#: TwinGP constructor arguments kept in the JSON (the learnt widths go to the npz).
_TGP_HYPER = ("width_x", "width_y", "width_scale", "reg_x", "reg_y", "knn", "ridge_alpha", "init", "method",
              "max_iter", "gtol")
#: GaussianMixture settings kept in the JSON.
_GMM_HYPER = ("covariance_type", "reg_covar", "max_iter", "tol")


class ModelFileError(ValueError):
    """A 3D-stage model file is missing, corrupt or inconsistent; the message names the file and the field.

    Attributes:
        path: the offending file (or folder).
        field: the offending field / array name, or None.
    """

    def __init__(self, message: str, path: str | Path, field: str | None = None) -> None:
        self.path = str(path)
        self.field = field
        where = f"{self.path}: field {field!r}: " if field else f"{self.path}: "
        super().__init__(where + message)


# --------------------------------------------------------------------------- paths and config


def model_files(model_dir: str | Path) -> tuple[Path, Path]:
    """``(npz, json)`` paths of the 3D stage in ``model_dir``."""
    d = Path(model_dir)
    return d / NPZ_NAME, d / JSON_NAME


def config_to_dict(config: SelfOcc3DConfig) -> dict[str, Any]:
    """The config as a JSON-able dict (all fields)."""
    return json.loads(json.dumps(dataclasses.asdict(config)))


def config_from_dict(d: Mapping[str, Any], path: str | Path = "<config>") -> SelfOcc3DConfig:
    """A :class:`SelfOcc3DConfig` from :func:`config_to_dict`'s dict; unknown or bad fields raise ModelFileError."""
    if not isinstance(d, Mapping):
        raise ModelFileError("must be an object", path, "config")
    known = {f.name for f in dataclasses.fields(SelfOcc3DConfig)}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ModelFileError(f"unknown field(s) {unknown}; known: {sorted(known)}", path, "config")
    try:
        return SelfOcc3DConfig(**dict(d))
    except TypeError as exc:
        raise ModelFileError(str(exc), path, "config") from None


def sha256_file(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


# --------------------------------------------------------------------------- save


def _arrays(model: SelfOcc3D) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The npz arrays and the JSON pieces (hyperparameters, sizes) of a fitted model."""
    for attr in ("classifier_", "cascade_", "limits_", "model_lengths_", "base_", "global_base_", "bones_"):
        if not hasattr(model, attr):
            raise ValueError(f"the SelfOcc3D model is not fitted (no {attr}); call fit() before saving")
    clf: ViewClassifier = model.classifier_
    gmms: list[GaussianMixture] = clf.mixtures_
    cov_types = {g.covariance_type for g in gmms}
    if len(cov_types) != 1:
        raise ValueError(f"the view classifier mixes covariance types {sorted(cov_types)}")
    cascade: CascadedTGP = model.cascade_
    keys = sorted(cascade.models_)
    tables: list[np.ndarray] = []
    table_of: dict[tuple[tuple[int, ...], bytes], int] = {}

    def table(a: np.ndarray) -> int:
        a = np.ascontiguousarray(a, dtype=np.float64)
        key = (a.shape, hashlib.sha256(a.tobytes()).digest())
        if key not in table_of:
            table_of[key] = len(tables)
            tables.append(a)
        return table_of[key]

    index, widths, xm, ym, W = [], [], [], [], []
    hyper: dict[str, Any] | None = None
    for v, d in keys:
        m: TwinGP = cascade.models_[(v, d)]
        h = {k: getattr(m, k) for k in _TGP_HYPER}
        if hyper is None:
            hyper = h
        elif h != hyper:
            raise ValueError(f"twin GP {(v, d)} has hyperparameters {h}, others {hyper}; cannot save")
        index.append([v, d, table(m.X_), table(m.Y_)])
        widths.append([m.width_x_, m.width_y_])
        xm.append(m.x_mean_)
        ym.append(m.y_mean_)
        W.append(m.ridge_W_)
    shapes = {t.shape for t in tables}
    if len(shapes) != 1:
        raise ValueError(f"twin GP training tables have different shapes {sorted(shapes)}")
    arrays = {
        "bones": np.asarray(model.bones_, dtype=np.int64),
        "root": np.asarray(model.root_, dtype=np.int64),
        "base": np.asarray(model.base_, dtype=np.float64),
        "global_base": np.asarray(model.global_base_, dtype=np.float64),
        "model_lengths": np.asarray(model.model_lengths_, dtype=np.float64),
        "limits_occupancy": np.asarray(model.limits_.occupancy, dtype=bool),
        "gmm_n_components": np.asarray([g.n_components_ for g in gmms], dtype=np.int64),
        "gmm_log_priors": np.asarray(clf.log_priors_, dtype=np.float64),
        "gmm_weights": np.concatenate([g.weights_ for g in gmms]).astype(np.float64),
        "gmm_means": np.concatenate([g.means_ for g in gmms]).astype(np.float64),
        "gmm_covariances": np.concatenate([g.covariances_ for g in gmms]).astype(np.float64),
        "tgp_table": np.stack(tables),
        "tgp_index": np.asarray(index, dtype=np.int64),
        "tgp_widths": np.asarray(widths, dtype=np.float64),
        "tgp_x_mean": np.stack(xm).astype(np.float64),
        "tgp_y_mean": np.stack(ym).astype(np.float64),
        "tgp_ridge_W": np.stack(W).astype(np.float64),
    }
    g0 = gmms[0]
    info = {
        "tgp_hyperparameters": hyper,
        "route": cascade.route,
        "gmm": {k: getattr(g0, k) for k in _GMM_HYPER},
        "gmm_fit": [{"n_iter": int(g.n_iter_), "converged": bool(g.converged_),
                     "mean_log_likelihood": float(g.lower_bound_)} for g in gmms],
        "sizes": {
            "n_views": int(model.n_views_), "n_joints": int(model.n_joints_), "n_bones": len(model.bones_),
            "feature_dim": int(arrays["gmm_means"].shape[1]), "n_mixtures": len(arrays["gmm_weights"]),
            "n_tgp": len(keys), "n_tables": len(tables), "n_train_poses": int(tables[0].shape[0]),
            "limits_cells": list(arrays["limits_occupancy"].shape[1:]),
        },
    }
    return arrays, info


def save_stage3d(model: SelfOcc3D, model_dir: str | Path, training: Mapping[str, Any] | None = None) -> Path:
    """Write ``model_dir/stage3d.npz`` and ``model_dir/stage3d.json`` atomically; return the JSON path.

    Args:
        model: a fitted :class:`SelfOcc3D`.
        model_dir: the folder (created when missing).
        training: JSON-able description of the training data (clips, frames per clip, seed, ...),
            stored as ``training``; its ``request`` entry (what the trainer was asked for) is what
            :func:`stage3d_matches` compares.
    """
    arrays, info = _arrays(model)
    npz_path, json_path = model_files(model_dir)

    def write_npz(tmp: Path) -> None:
        with open(tmp, "wb") as fh:  # a file object: savez does not append ".npz" to the temporary name
            np.savez_compressed(fh, **arrays)

    atomic_write(npz_path, write_npz)
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "estimator": "selfocc",
        "config": config_to_dict(model.config),
        "joint_names": list(model.joint_names_),
        **info,
        "training": json.loads(json.dumps(dict(training or {}))),
        "npz_file": NPZ_NAME,
        "npz_bytes": npz_path.stat().st_size,
        "npz_sha256": sha256_file(npz_path),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    return atomic_write_json(json_path, meta)


# --------------------------------------------------------------------------- load


def read_stage3d_meta(model_dir: str | Path) -> dict[str, Any]:
    """The validated ``stage3d.json`` of ``model_dir`` (format, version and required fields checked)."""
    _, json_path = model_files(model_dir)
    if not json_path.is_file():
        raise ModelFileError(f"3D-stage model file not found (train one with 'python -m pipeline train "
                             f"--estimator selfocc --out {Path(model_dir)}')", json_path)
    try:
        meta = json.loads(json_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise ModelFileError(f"cannot read: {exc}", json_path) from None
    except json.JSONDecodeError as exc:
        raise ModelFileError(f"not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}", json_path) from None
    if not isinstance(meta, dict):
        raise ModelFileError("must be a JSON object", json_path)
    if meta.get("format") != FORMAT:
        raise ModelFileError(f"is {meta.get('format')!r}, expected {FORMAT!r}", json_path, "format")
    if meta.get("version") != VERSION:
        raise ModelFileError(f"is {meta.get('version')!r}; this PoseSynth reads version {VERSION} (retrain with "
                             "'python -m pipeline train --estimator selfocc --force')", json_path, "version")
    for key, kind in (("config", dict), ("joint_names", list), ("tgp_hyperparameters", dict), ("route", str),
                      ("gmm", dict), ("sizes", dict), ("npz_sha256", str)):
        if not isinstance(meta.get(key), kind):
            raise ModelFileError(f"missing or not a {kind.__name__}", json_path, key)
    sizes = meta["sizes"]
    for key in ("n_views", "n_joints", "n_bones", "feature_dim", "n_mixtures", "n_tgp", "n_tables",
                "n_train_poses"):
        v = sizes.get(key)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ModelFileError(f"is {v!r}, expected a positive integer", json_path, f"sizes.{key}")
    if len(meta["joint_names"]) != sizes["n_joints"]:
        raise ModelFileError(f"has {len(meta['joint_names'])} names, sizes.n_joints is {sizes['n_joints']}",
                             json_path, "joint_names")
    return meta


def _expect(arrays: Mapping[str, np.ndarray], name: str, shape: tuple[int | None, ...], kind: str,
            npz_path: Path, json_path: Path) -> np.ndarray:
    if name not in arrays:
        raise ModelFileError(f"array missing (the file has {sorted(arrays)})", npz_path, name)
    a = arrays[name]
    if a.dtype.kind not in kind:
        raise ModelFileError(f"has dtype {a.dtype}, expected kind {kind!r}", npz_path, name)
    if a.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, a.shape, strict=True)):
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ModelFileError(f"has shape {a.shape}, but {json_path.name} 'sizes' describes {want} (the JSON "
                             "does not match the npz)", npz_path, name)
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise ModelFileError("holds NaN or infinite values", npz_path, name)
    return a


def _read_npz(npz_path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(npz_path, allow_pickle=False) as z:
            return {k: np.asarray(z[k]) for k in z.files}
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, KeyError) as exc:
        raise ModelFileError(f"corrupt or truncated npz ({type(exc).__name__}: {exc})", npz_path) from None


def _view_classifier(meta: Mapping[str, Any], config: SelfOcc3DConfig, cov_type: str, n_comp: np.ndarray,
                     log_priors: np.ndarray, weights: np.ndarray, means: np.ndarray, covs: np.ndarray,
                     json_path: Path) -> ViewClassifier:
    """The view classifier of :func:`load_stage3d`: one Gaussian mixture per view from the stacked arrays."""
    gmm = meta["gmm"]
    V = len(n_comp)
    try:
        clf = ViewClassifier(config.n_components, cov_type, float(gmm["reg_covar"]), int(gmm["max_iter"]),
                             float(gmm["tol"]), seed=config.seed)
        mixtures = []
        start = 0
        for v in range(V):
            k = int(n_comp[v])
            g = GaussianMixture(config.n_components, cov_type, float(gmm["reg_covar"]), int(gmm["max_iter"]),
                                float(gmm["tol"]), seed=[config.seed, v])
            g.n_components_ = k
            g.weights_ = weights[start:start + k]
            g.means_ = means[start:start + k]
            g.covariances_ = covs[start:start + k]
            if cov_type == "full":
                g._chol = np.linalg.cholesky(g.covariances_)
            fit = (meta.get("gmm_fit") or [{}] * V)[v] if len(meta.get("gmm_fit") or []) == V else {}
            g.n_iter_ = int(fit.get("n_iter", 0))
            g.converged_ = bool(fit.get("converged", True))
            g.lower_bound_ = float(fit.get("mean_log_likelihood", float("nan")))
            mixtures.append(g)
            start += k
        clf.mixtures_ = mixtures
        clf.log_priors_ = log_priors
    except (KeyError, TypeError, ValueError, np.linalg.LinAlgError) as exc:
        raise ModelFileError(f"bad view-classifier settings or covariances: {exc}", json_path, "gmm") from None
    return clf


def _cascade(meta: Mapping[str, Any], config: SelfOcc3DConfig, index: np.ndarray, table: np.ndarray,
            widths: np.ndarray, xm: np.ndarray, ym: np.ndarray, ridge: np.ndarray, npz_path: Path,
            json_path: Path) -> CascadedTGP:
    """The cascade of twin GPs of :func:`load_stage3d`; each GP's inputs and outputs are rows of ``table``."""
    V, M = meta["sizes"]["n_views"], meta["sizes"]["n_tgp"]
    hyper = meta["tgp_hyperparameters"]
    unknown = sorted(set(hyper) - set(_TGP_HYPER))
    if unknown:
        raise ModelFileError(f"unknown field(s) {unknown}", json_path, "tgp_hyperparameters")
    try:
        cascade = CascadedTGP(V, route=meta["route"], **{k: v for k, v in config.tgp.items()})
    except ValueError as exc:
        raise ModelFileError(str(exc), json_path, "route") from None
    models: dict[tuple[int, int], TwinGP] = {}
    for m in range(M):
        v, d, ix, iy = (int(x) for x in index[m])
        try:
            tgp = TwinGP(**hyper)
        except (TypeError, ValueError) as exc:
            raise ModelFileError(str(exc), json_path, "tgp_hyperparameters") from None
        tgp.X_, tgp.Y_ = table[ix], table[iy]
        tgp._xx = np.sum(tgp.X_ * tgp.X_, axis=1)
        tgp.width_x_, tgp.width_y_ = float(widths[m, 0]), float(widths[m, 1])
        tgp.x_mean_, tgp.y_mean_, tgp.ridge_W_ = xm[m], ym[m], ridge[m]
        models[(v, d)] = tgp
    directions = (1, -1) if cascade.route == "shortest" else (1,)
    missing = [(v, d) for v in range(V) for d in directions if (v, d) not in models]
    if missing:
        raise ModelFileError(f"no twin GP for (view, direction) {missing[:4]}... of route {cascade.route!r}",
                             npz_path, "tgp_index")
    cascade.models_ = models
    return cascade


def load_stage3d(model_dir: str | Path, verify_hash: bool = True) -> SelfOcc3D:
    """The :class:`SelfOcc3D` saved by :func:`save_stage3d` in ``model_dir``; raises ModelFileError.

    ``verify_hash``: check the npz's SHA-256 against the JSON (default; catches truncation and a
    JSON that belongs to another npz before anything is parsed).
    """
    meta = read_stage3d_meta(model_dir)
    npz_path, json_path = model_files(model_dir)
    if not npz_path.is_file():
        raise ModelFileError(f"model array file missing ({json_path.name} refers to it)", npz_path)
    if verify_hash:
        digest = sha256_file(npz_path)
        if digest != meta["npz_sha256"]:
            raise ModelFileError(f"SHA-256 of {npz_path.name} is {digest[:12]}..., {json_path.name} says "
                                 f"{meta['npz_sha256'][:12]}...: the npz is truncated, corrupt or from another "
                                 "training (retrain with --force)", json_path, "npz_sha256")
    arrays = _read_npz(npz_path)
    s = meta["sizes"]
    V, J, B, D, K, M, T, N = (s[k] for k in ("n_views", "n_joints", "n_bones", "feature_dim", "n_mixtures", "n_tgp",
                                             "n_tables", "n_train_poses"))
    if D != 3 * B:
        raise ModelFileError(f"is {D}, expected 3 * n_bones = {3 * B}", json_path, "sizes.feature_dim")

    def get(name: str, shape: tuple[int | None, ...], kind: str = "f") -> np.ndarray:
        return _expect(arrays, name, shape, kind, npz_path, json_path)

    config = config_from_dict(meta["config"], json_path)
    bones = get("bones", (B, 2), "iu").astype(np.int64)
    root = int(get("root", (), "iu"))
    if bones.min() < 0 or bones.max() >= J or not 0 <= root < J:
        raise ModelFileError(f"joint indices outside 0..{J - 1}", npz_path, "bones")
    base = get("base", (V, B))
    global_base = get("global_base", (B,))
    lengths = get("model_lengths", (B,))
    occ = get("limits_occupancy", (B, None, None), "b")
    n_comp = get("gmm_n_components", (V,), "iu").astype(np.int64)
    if int(n_comp.sum()) != K or n_comp.min() < 1:
        raise ModelFileError(f"sums to {int(n_comp.sum())}, sizes.n_mixtures is {K}", npz_path, "gmm_n_components")
    log_priors = get("gmm_log_priors", (V,))
    weights = get("gmm_weights", (K,))
    means = get("gmm_means", (K, D))
    gmm = meta["gmm"]
    cov_type = gmm.get("covariance_type")
    if cov_type not in ("diag", "full"):
        raise ModelFileError(f"is {cov_type!r}, expected 'diag' or 'full'", json_path, "gmm.covariance_type")
    covs = get("gmm_covariances", (K, D) if cov_type == "diag" else (K, D, D))
    table = get("tgp_table", (T, N, D))
    index = get("tgp_index", (M, 4), "iu").astype(np.int64)
    widths = get("tgp_widths", (M, 2))
    xm, ym = get("tgp_x_mean", (M, D)), get("tgp_y_mean", (M, D))
    ridge = get("tgp_ridge_W", (M, D, D))
    if index[:, 2:].min() < 0 or index[:, 2:].max() >= T:
        raise ModelFileError(f"table index outside 0..{T - 1}", npz_path, "tgp_index")

    model = SelfOcc3D(config)
    model.bones_ = bones
    model.root_ = root
    model.n_joints_ = J
    model.joint_names_ = [str(n) for n in meta["joint_names"]]
    model.n_views_ = V
    model.base_ = base
    model.global_base_ = global_base
    model.limits_ = BoneAngleLimits(occ)
    model.model_lengths_ = lengths

    model.classifier_ = _view_classifier(meta, config, cov_type, n_comp, log_priors, weights, means, covs, json_path)

    model.cascade_ = _cascade(meta, config, index, table, widths, xm, ym, ridge, npz_path, json_path)
    return model


def stage3d_matches(model_dir: str | Path, config: SelfOcc3DConfig, training: Mapping[str, Any]) -> bool:
    """True when ``model_dir`` holds a loadable 3D stage trained with this config and training description."""
    try:
        meta = read_stage3d_meta(model_dir)
        npz_path, _ = model_files(model_dir)
        if not npz_path.is_file() or sha256_file(npz_path) != meta["npz_sha256"]:
            return False
    except ModelFileError:
        return False
    want = json.loads(json.dumps(dict(training)))
    return meta["config"] == config_to_dict(config) and meta.get("training", {}).get("request") == want.get("request")


__all__ = [
    "FORMAT",
    "JSON_NAME",
    "NPZ_NAME",
    "VERSION",
    "ModelFileError",
    "config_from_dict",
    "config_to_dict",
    "load_stage3d",
    "model_files",
    "read_stage3d_meta",
    "save_stage3d",
    "sha256_file",
    "stage3d_matches",
]
