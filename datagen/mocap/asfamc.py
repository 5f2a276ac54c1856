"""Acclaim ASF (skeleton) + AMC (motion) reader, as used by CMU (numpy only).

Joints of the resulting Motion: ``root`` plus every ASF bone, parents before
children (depth first along ``:hierarchy``). A bone's joint is the bone's
START (``lfemur`` = hip, ``ltibia`` = knee, ``lfoot`` = ankle, ``lhumerus`` =
shoulder); the bone's end is the start of its children, and every leaf bone
gets an end site at its end (``head_end`` = head top, ``ltoes_end`` = toe tip,
``lfingers_end``, ``lthumb_end``).

Kinematics (the standard Acclaim/CMU one, e.g. the CMU mocapPlayer and
AMCParser): with ``C`` the bone's ``axis`` rotation and ``M`` its AMC rotation,
the bone's world rotation is ``G = G_parent @ C @ M @ C^-1`` and its end is
``start + G @ (length * direction)`` (direction and axis are in the ASF's
global frame). Rotations are composed in the listed order, first listed
applied first: ``axis 0 0 20 XYZ`` -> ``C = Rz(20) @ Ry(0) @ Rx(0)``,
``dof rx ry rz`` -> ``M = Rz(rz) @ Ry(ry) @ Rx(rx)``; the root uses
``:root orientation`` / ``axis`` for ``C`` and the R* entries of
``:root order`` for ``M``. AMC root translation (TX/TY/TZ) is the root's
absolute position; axes without a T* entry keep ``:root position``.

Units: lengths are multiplied by ``scale`` metres per unit. Default
``0.0254 / L`` with ``L`` the ASF ``:units length`` value: CMU files say
``length 0.45``, giving the CMU unit 0.0254 / 0.45 = 0.056444 m. Angles are
degrees unless ``:units angle rad`` (ASF) or ``:RADIANS`` (AMC). World frame:
Y up -> Z up, ``(x, y, z) -> (x, -z, y)``. CMU AMC files carry no frame rate;
``fps`` defaults to 120 (CMU capture rate).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datagen.mocap._text import read_lines
from datagen.mocap.asf import _ROT_DOFS, AsfSkeleton, _axis_matrix, parse_asf
from datagen.mocap.errors import MocapError
from datagen.mocap.motion import Motion, guess_scale
from datagen.mocap.rotations import Y_UP_TO_Z_UP, change_basis, euler_product

#: Frame rate assumed for AMC files (CMU captured at 120 Hz; AMC stores none).
AMC_DEFAULT_FPS = 120.0

def parse_amc(path: str | Path, sk: AsfSkeleton) -> tuple[np.ndarray, dict[str, np.ndarray], bool]:
    """Parse an AMC file against a skeleton.

    Returns:
        ``(frame_numbers (F,), values {bone: (F, n_dof)}, degrees)``; values
        are in file units (angles as in the file, root translation in length
        units).

    Raises:
        MocapError: unknown bones, wrong value counts, non-numeric or
            non-finite values, missing or repeated bones in a frame.
    """
    path = Path(path)
    lines = read_lines(path)
    ndof = {"root": len(sk.root_order)}
    ndof.update({b: len(bone.dof) for b, bone in sk.bones.items()})
    start, deg = _amc_header(path, lines, sk.angle_deg)
    vals, where, lnos, frame_ids, frame_lines = _amc_scan_frames(path, lines, start, sk, ndof)
    F = len(frame_ids)
    if F == 0:
        raise MocapError("AMC file has no frames", path, line=len(lines))
    fids = np.array(frame_ids, dtype=np.int64)
    if len(fids) > 1 and np.any(np.diff(fids) <= 0):
        k = int(np.flatnonzero(np.diff(fids) <= 0)[0]) + 1
        raise MocapError(f"frame number {fids[k]} does not increase", path, line=frame_lines[k])
    out: dict[str, np.ndarray] = {}
    for b, n in ndof.items():
        out[b] = _amc_bone_values(path, b, n, F, vals[b], where[b], lnos[b], frame_ids, frame_lines)
    return fids, out, deg


def _amc_header(path: Path, lines: list[str], deg: bool) -> tuple[int, bool]:
    """Skip the header (comments, ``:FULLY-SPECIFIED``, ``:DEGREES``/``:RADIANS``).

    Returns:
        ``(index of the first data line, degrees)``, ``deg`` being the default.
    """
    start = None
    for i, raw in enumerate(lines):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        if s.startswith(":"):
            k = s.lower()
            if k.startswith(":degrees"):
                deg = True
            elif k.startswith(":radians"):
                deg = False
            continue
        start = i
        break
    if start is None:
        raise MocapError("AMC file has no frames", path, line=len(lines))
    return start, deg


def _amc_scan_frames(
    path: Path, lines: list[str], start: int, sk: AsfSkeleton, ndof: dict[str, int]
) -> tuple[dict[str, list[str]], dict[str, list[int]], dict[str, list[int]], list[int], list[int]]:
    """Collect the data lines from ``start`` on, checking bone names and value counts.

    Returns:
        ``(values, frame_index, line_numbers, frame_ids, frame_lines)``: per bone its
        value tokens, the frame index and the line number of each occurrence; then
        the file's frame numbers and the line each stands on.
    """
    vals: dict[str, list[str]] = {b: [] for b in ndof}
    where: dict[str, list[int]] = {b: [] for b in ndof}  # frame index per occurrence
    lnos: dict[str, list[int]] = {b: [] for b in ndof}
    frame_ids: list[int] = []
    frame_lines: list[int] = []
    f = -1
    for i in range(start, len(lines)):
        parts = lines[i].split()
        if not parts:
            continue
        head = parts[0]
        if head.isdigit():
            if len(parts) != 1:
                raise MocapError(f"frame number line has extra values {parts[1:]}", path, line=i + 1)
            frame_ids.append(int(head))
            frame_lines.append(i + 1)
            f += 1
            continue
        if head.startswith("#"):
            continue
        n = ndof.get(head)
        if n is None:
            if head.lstrip("-+").replace(".", "", 1).isdigit():
                raise MocapError(f"bad frame number {head!r}", path, line=i + 1)
            raise MocapError(
                f"AMC names bone {head!r}, which the skeleton {sk.path.name} does not have",
                path,
                line=i + 1,
                field=head,
            )
        if f < 0:
            raise MocapError(f"bone line {head!r} before the first frame number", path, line=i + 1)
        if len(parts) - 1 != n:
            what = " ".join(sk.root_order) if head == "root" else " ".join(sk.bones[head].dof) or "no dof"
            raise MocapError(
                f"bone {head!r} has {len(parts) - 1} values, expected {n} ({what})",
                path,
                line=i + 1,
                field=head,
            )
        vals[head].extend(parts[1:])
        where[head].append(f)
        lnos[head].append(i + 1)
    return vals, where, lnos, frame_ids, frame_lines


def _amc_bone_values(
    path: Path,
    b: str,
    n: int,
    F: int,
    vals: list[str],
    where: list[int],
    lnos: list[int],
    frame_ids: list[int],
    frame_lines: list[int],
) -> np.ndarray:
    """One bone's ``(F, n)`` values; refuses a bone missing or repeated in a frame, and bad numbers."""
    occ = np.array(where, dtype=np.int64)
    if n == 0:
        return np.zeros((F, 0))
    expect = np.arange(F)
    if len(occ) != F or np.any(occ != expect):
        # find the first frame where the bone is missing or repeated
        counts = np.bincount(occ, minlength=F) if len(occ) else np.zeros(F, dtype=np.int64)
        k = int(np.flatnonzero(counts != 1)[0])
        problem = "missing" if counts[k] == 0 else f"given {int(counts[k])} times"
        raise MocapError(
            f"bone {b!r} is {problem} in frame {frame_ids[k]}", path, line=frame_lines[k], field=b
        )
    try:
        arr = np.array(vals, dtype=np.float64).reshape(F, n)
    except ValueError:
        for r, ln in enumerate(lnos):
            for tok in vals[r * n : (r + 1) * n]:
                try:
                    float(tok)
                except ValueError:
                    raise MocapError(
                        f"value {tok!r} for bone {b!r} is not a number", path, line=ln, field=b
                    ) from None
        raise
    if not np.isfinite(arr).all():
        r, c = np.argwhere(~np.isfinite(arr))[0]
        raise MocapError(
            f"value {arr[r, c]!r} for bone {b!r} is not finite", path, line=lnos[r], field=b
        )
    return arr


def find_asf(amc_path: str | Path) -> Path:
    """Find the ASF for an AMC file in the same folder.

    The subject number is the AMC name up to the first ``_``: ``07_05-walk.amc``
    -> subject ``07`` -> ``07.asf`` (preferred) or ``07-<anything>.asf``;
    ``49_08_cartwheel.amc`` -> ``49.asf``.

    Raises:
        MocapError: none or several candidates (the message lists what was tried).
    """
    amc_path = Path(amc_path)
    subject = amc_path.name.split("_", 1)[0]
    if subject.lower().endswith(".amc"):
        subject = subject[:-4]
    folder = amc_path.parent
    cands = []
    if folder.is_dir():
        for p in sorted(folder.iterdir()):
            if p.suffix.lower() != ".asf" or not p.is_file():
                continue
            stem = p.stem
            if stem == subject:
                return p
            if stem.startswith(subject) and not stem[len(subject)].isalnum():
                cands.append(p)
    if len(cands) == 1:
        return cands[0]
    if not cands:
        raise MocapError(
            f"no ASF skeleton found for this AMC: looked for {subject}.asf or {subject}-*.asf / "
            f"{subject}_*.asf in {folder} (pass asf=...)",
            amc_path,
        )
    raise MocapError(
        f"several ASF candidates for subject {subject!r}: {', '.join(p.name for p in cands)} (pass asf=...)",
        amc_path,
    )


def _resolve_scale(scale: float | str | None, sk: AsfSkeleton, rest_extent: float) -> tuple[float, str]:
    from datagen.mocap.motion import UNIT_SCALES

    if scale is None:
        return 0.0254 / sk.length_unit, f"inch/{sk.length_unit:g}"
    if isinstance(scale, str):
        key = scale.lower()
        if key == "auto":
            name, s = guess_scale(rest_extent)
            return s, f"auto:{name}"
        if key in UNIT_SCALES:
            return UNIT_SCALES[key], key
        raise MocapError(
            f"unknown scale {scale!r} (a number, 'auto' or one of {', '.join(UNIT_SCALES)})", sk.path
        )
    s = float(scale)
    if not (s > 0):
        raise MocapError(f"scale must be positive, got {scale!r}", sk.path)
    return s, "given"


def load_asf_amc(
    asf: str | Path,
    amc: str | Path | None = None,
    *,
    scale: float | str | None = None,
    fps: float | None = None,
) -> Motion:
    """Read an ASF skeleton and (optionally) an AMC motion into a Motion.

    Args:
        asf: the ``.asf`` file.
        amc: the ``.amc`` file; ``None`` gives a one-frame rest-pose Motion.
        scale: metres per ASF length unit. ``None`` = ``0.0254 / (:units
            length)`` (CMU: 0.056444 m); a float; ``"auto"``; or a unit name.
        fps: frame rate (AMC stores none); default :data:`AMC_DEFAULT_FPS`.

    Returns:
        Motion in metres, world Z up; ``frame_ids`` are the AMC frame numbers.

    Raises:
        MocapError: malformed files (names file and line/field).
    """
    sk = parse_asf(asf)
    order = sk.order
    parents, offsets, end_par, end_off = _rest_skeleton(sk)
    if amc is None:
        fids, values, deg = _rest_pose_values(sk)
    else:
        fids, values, deg = parse_amc(amc, sk)
    rots, trans = _local_transforms(sk, values, deg, offsets, len(fids))

    from datagen.mocap.bvh import rest_extent_units

    s, unit = _resolve_scale(scale, sk, rest_extent_units(offsets, parents, end_par, end_off))
    A = Y_UP_TO_Z_UP
    return Motion(
        joint_names=list(order),
        parents=parents,
        offsets=offsets @ A.T * s,
        local_rotations=change_basis(rots, A),
        translations=trans @ A.T * s,
        fps=AMC_DEFAULT_FPS if fps is None else float(fps),
        source=str(amc if amc is not None else asf),
        scale=s,
        end_site_parents=end_par,
        end_site_offsets=end_off @ A.T * s,
        frame_ids=fids,
        format="asf/amc" if amc is not None else "asf",
        channels=[tuple(sk.root_order)] + [tuple(sk.bones[b].dof) for b in order[1:]],
        meta={
            "asf": str(sk.path),
            "amc": None if amc is None else str(amc),
            "unit": unit,
            "length_unit": sk.length_unit,
            "degrees": deg,
        },
    )


def _rest_skeleton(sk: AsfSkeleton) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(parents, offsets, end_site_parents, end_site_offsets)`` of the skeleton, ASF units and frame.

    A bone's joint sits at its start, so its offset is its parent bone's vector
    (zero under the root); every leaf bone gets an end site at its end.
    """
    order = sk.order
    J = len(order)
    index = {b: k for k, b in enumerate(order)}
    parents = np.array([-1] + [index[sk.parent[b]] for b in order[1:]], dtype=np.int64)
    vec = {b: sk.bones[b].direction * sk.bones[b].length for b in sk.bones}
    offsets = np.zeros((J, 3))
    offsets[0] = sk.root_position
    for k, b in enumerate(order[1:], start=1):
        p = sk.parent[b]
        offsets[k] = 0.0 if p == "root" else vec[p]
    leaves = [b for b in order[1:] if not sk.children.get(b)]
    end_par = np.array([index[b] for b in leaves], dtype=np.int64)
    end_off = np.array([vec[b] for b in leaves]).reshape(-1, 3)
    return parents, offsets, end_par, end_off


def _rest_pose_values(sk: AsfSkeleton) -> tuple[np.ndarray, dict[str, np.ndarray], bool]:
    """One frame of AMC-like values for the rest pose: root at ``:root position``, no rotation."""
    fids = np.array([0])
    values = {b: np.zeros((1, len(bone.dof))) for b, bone in sk.bones.items()}
    values["root"] = np.array(
        [[sk.root_position["XYZ".index(t[1])] if t[0] == "T" else 0.0 for t in sk.root_order]]
    )
    return fids, values, sk.angle_deg


def _local_transforms(
    sk: AsfSkeleton, values: dict[str, np.ndarray], deg: bool, offsets: np.ndarray, F: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame local rotations ``(F, J, 3, 3)`` (``C @ M @ C^-1``) and translations ``(F, J, 3)``."""
    order = sk.order
    J = len(order)
    rots = np.empty((F, J, 3, 3))
    trans = np.broadcast_to(offsets, (F, J, 3)).copy()
    # root
    C = _axis_matrix(sk.root_orientation, sk.root_axis_order, sk.angle_deg)
    rv = values["root"]
    r_axes = [t[1] for t in sk.root_order if t[0] == "R"]
    r_cols = [c for c, t in enumerate(sk.root_order) if t[0] == "R"]
    ang = rv[:, r_cols]
    ang = np.deg2rad(ang) if deg else ang
    rev = "".join(r_axes)[::-1]
    M = euler_product(ang[:, ::-1], rev)
    rots[:, 0] = C @ M @ C.T
    for c, t in enumerate(sk.root_order):
        if t[0] == "T":
            trans[:, 0, "XYZ".index(t[1])] = rv[:, c]
    # bones
    for k, b in enumerate(order[1:], start=1):
        bone = sk.bones[b]
        C = _axis_matrix(bone.axis, bone.axis_order, sk.angle_deg)
        v = values[b]
        if bone.dof:
            a = np.deg2rad(v) if deg else v
            rev = "".join(_ROT_DOFS[d] for d in bone.dof)[::-1]
            M = euler_product(a[:, ::-1], rev)
            rots[:, k] = C @ M @ C.T
        else:
            rots[:, k] = np.eye(3)
    return rots, trans
