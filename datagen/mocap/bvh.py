"""BVH reader (numpy only).

Accepts any joint names, any rotation channel order per joint, position
channels on any joint, several roots, End Sites, LF/CRLF/CR line endings and
tabs or spaces. The MOTION block is parsed in one go with numpy.

Semantics (identical to Blender's ``io_anim_bvh`` importer, which is the
reference the tests compare against):

* A joint with rotation channels ``Zrotation Yrotation Xrotation`` and values
  ``(z, y, x)`` degrees has local rotation ``Rz(z) @ Ry(y) @ Rx(x)`` (channel
  order = left-to-right matrix product); missing rotation axes are 0.
* A joint with any position channel uses ``(Xposition, Yposition,
  Zposition)`` (missing ones = 0) as its translation from its parent instead
  of its OFFSET; joints without position channels use OFFSET.
* Joint names with spaces are joined with ``_``; duplicate names get
  ``.001``, ``.002``, ... suffixes (as Blender does).
* Lengths are multiplied by ``scale`` (metres per file unit). BVH files carry no
  unit, and the CMU conversions here use two (cgspeed: CMU units of 0.0254/0.45 m;
  Daz-friendly: centimetres), so the default guesses the unit from the rest
  skeleton's height (``"auto"``: the unit that makes it closest to 1.7 m; CMU units
  win for any skeleton 1.15-2.5 m tall in them). Pass a number or a unit name to
  fix it. Positions are then mapped from Y up to world Z up,
  ``(x, y, z) -> (x, -z, y)``.
* BVH frame ``i`` (0-based line in MOTION) is ``Motion`` frame ``i``; Blender's
  importer puts it at scene frame ``frame_start + i``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datagen.mocap._text import parse_float, read_lines
from datagen.mocap.errors import MocapError
from datagen.mocap.motion import Motion, guess_scale, snap_fps
from datagen.mocap.rotations import Y_UP_TO_Z_UP, change_basis, euler_product

_ROT = {"xrotation": "X", "yrotation": "Y", "zrotation": "Z"}
_POS = {"xposition": 0, "yposition": 1, "zposition": 2}


class _Joint:
    __slots__ = ("channels", "end_offsets", "line", "name", "offset", "parent")

    def __init__(self, name: str, parent: int, line: int) -> None:
        self.name = name
        self.parent = parent
        self.offset: np.ndarray | None = None
        self.channels: list[str] = []
        self.line = line
        self.end_offsets: list[np.ndarray] = []


def _tokens(lines: list[str], stop: int) -> list[tuple[str, int]]:
    out = []
    for i in range(stop):
        for tok in lines[i].split():
            out.append((tok, i + 1))
    return out


# long function: one token state machine (block stack, pending '{', End Site flag) reads best whole
def _parse_hierarchy(path: Path, lines: list[str], motion_idx: int) -> list[_Joint]:
    """Parse HIERARCHY ... up to line index ``motion_idx`` (the MOTION line)."""
    toks = _tokens(lines, motion_idx)
    if not toks or toks[0][0].upper() != "HIERARCHY":
        ln = toks[0][1] if toks else 1
        raise MocapError("missing HIERARCHY keyword (not a BVH file?)", path, line=ln)
    joints: list[_Joint] = []
    names: set[str] = set()
    # stack entries: joint index, or -1 for an End Site block
    stack: list[int] = []
    pos = 1
    n = len(toks)
    pending: int | None = None  # joint/end site opened but '{' not yet seen
    pending_end = False
    end_site_offset_seen = True
    while pos < n:
        tok, ln = toks[pos]
        key = tok.upper()
        if (pending is not None or pending_end) and tok != "{":
            raise MocapError(f"expected '{{' after ROOT/JOINT/End Site, got {tok!r}", path, line=ln)
        if key in ("ROOT", "JOINT"):
            if key == "JOINT" and not stack:
                raise MocapError("JOINT outside of any ROOT block", path, line=ln)
            if key == "ROOT" and stack:
                raise MocapError("ROOT inside another joint's block", path, line=ln)
            if stack and stack[-1] == -1:
                raise MocapError("JOINT inside an End Site block", path, line=ln)
            name, pos = _joint_name(path, toks, pos, names)
            parent = stack[-1] if stack else -1
            joints.append(_Joint(name, parent, ln))
            pending, pending_end = len(joints) - 1, False
            continue
        if key == "END":
            if pos + 1 >= n or toks[pos + 1][0].upper() != "SITE":
                raise MocapError(f"unexpected token {tok!r} (expected 'End Site')", path, line=ln)
            if not stack or stack[-1] == -1:
                raise MocapError("End Site outside of a joint block", path, line=ln)
            pos += 2
            while pos < n and toks[pos][1] == ln and toks[pos][0] != "{":
                pos += 1  # optional name after End Site, ignored (as Blender does)
            pending, pending_end = None, True
            continue
        if tok == "{":
            if pending is None and not pending_end:
                raise MocapError("'{' without ROOT/JOINT/End Site", path, line=ln)
            if pending_end:
                stack.append(-1)
                end_site_offset_seen = False
            else:
                stack.append(pending)
            pending, pending_end = None, False
            pos += 1
            continue
        if tok == "}":
            if not stack:
                raise MocapError("unbalanced '}'", path, line=ln)
            top = stack.pop()
            if top == -1:
                if not end_site_offset_seen:
                    raise MocapError("End Site without OFFSET", path, line=ln)
            elif joints[top].offset is None:
                raise MocapError(f"joint {joints[top].name!r} has no OFFSET", path, line=ln)
            pos += 1
            continue
        if key == "OFFSET":
            if not stack:
                raise MocapError("OFFSET outside of a joint block", path, line=ln)
            _need(path, toks, pos, 4, "OFFSET", ln)
            vals = np.array(
                [parse_float(toks[pos + k][0], path, toks[pos + k][1], "OFFSET") for k in (1, 2, 3)]
            )
            if stack[-1] == -1:
                joints[_owner(stack)].end_offsets.append(vals)
                end_site_offset_seen = True
            else:
                if joints[stack[-1]].offset is not None:
                    raise MocapError(f"second OFFSET for joint {joints[stack[-1]].name!r}", path, line=ln)
                joints[stack[-1]].offset = vals
            pos += 4
            continue
        if key == "CHANNELS":
            if not stack or stack[-1] == -1:
                raise MocapError("CHANNELS outside of a joint block", path, line=ln)
            pos = _read_channels(path, toks, pos, joints[stack[-1]])
            continue
        raise MocapError(f"unexpected token {tok!r} in HIERARCHY", path, line=ln)
    if stack or pending is not None or pending_end:
        ln = joints[stack[-1]].line if stack and stack[-1] >= 0 else motion_idx + 1
        raise MocapError("HIERARCHY block not closed before MOTION (missing '}')", path, line=ln)
    if not joints:
        raise MocapError("HIERARCHY has no ROOT joint", path, line=toks[0][1])
    return joints


def _need(path: Path, toks: list[tuple[str, int]], pos: int, k: int, what: str, ln: int) -> None:
    """Refuse a keyword at token ``pos`` whose ``k`` tokens run past the end of the HIERARCHY."""
    if pos + k > len(toks):
        raise MocapError(f"file ends inside {what}", path, line=ln)


def _joint_name(path: Path, toks: list[tuple[str, int]], pos: int, names: set[str]) -> tuple[str, int]:
    """Read the name after the ROOT/JOINT token at ``pos``; returns ``(unique name, next token index)``.

    Words on the keyword's line up to ``{`` are joined with ``_``; a name already in
    ``names`` gets a ``.001``, ``.002``, ... suffix (as Blender does); the result is added.
    """
    tok, ln = toks[pos]
    n = len(toks)
    words = []
    pos += 1
    while pos < n and toks[pos][1] == ln and toks[pos][0] != "{":
        words.append(toks[pos][0])
        pos += 1
    if not words:
        raise MocapError(f"{tok} without a name", path, line=ln)
    name = "_".join(words)
    if name in names:
        base, k = name, 1
        while (name := f"{base}.{k:03d}") in names:
            k += 1
    names.add(name)
    return name, pos


def _read_channels(path: Path, toks: list[tuple[str, int]], pos: int, j: _Joint) -> int:
    """Read the CHANNELS line at token ``pos`` into ``j.channels``; returns the next token index."""
    ln = toks[pos][1]
    _need(path, toks, pos, 2, "CHANNELS", ln)
    cnt_tok = toks[pos + 1][0]
    try:
        cnt = int(cnt_tok)
    except ValueError:
        raise MocapError(f"CHANNELS count {cnt_tok!r} is not an integer", path, line=ln) from None
    if cnt < 0 or cnt > 6:
        raise MocapError(f"CHANNELS count {cnt} (must be 0..6)", path, line=ln)
    _need(path, toks, pos, 2 + cnt, "CHANNELS", ln)
    if j.channels:
        raise MocapError(f"second CHANNELS line for joint {j.name!r}", path, line=ln)
    chans = []
    for k in range(cnt):
        ctok, cln = toks[pos + 2 + k]
        low = ctok.lower()
        if low not in _ROT and low not in _POS:
            raise MocapError(
                f"unknown channel {ctok!r} for joint {j.name!r} (expected Xposition, Yposition, "
                f"Zposition, Xrotation, Yrotation or Zrotation; CHANNELS says {cnt})",
                path,
                line=cln,
            )
        if low in chans:
            raise MocapError(f"channel {ctok!r} repeated for joint {j.name!r}", path, line=cln)
        chans.append(low)
    j.channels = chans
    return pos + 2 + cnt


def _owner(stack: list[int]) -> int:
    for s in reversed(stack):
        if s >= 0:
            return s
    raise AssertionError("End Site without owner")


def _header_value(path: Path, lines: list[str], idx: int, label: str) -> tuple[str, int]:
    """Find the next non-empty line after ``idx`` and return (value, line index) for 'label:'."""
    i = idx + 1
    while i < len(lines) and not lines[i].strip():
        i += 1
    if i >= len(lines):
        raise MocapError(f"file ends before '{label}:' line of MOTION", path, line=len(lines))
    text = lines[i].strip()
    low = " ".join(text.lower().replace(":", " : ").split())
    want = " ".join(label.lower().split()) + " :"
    if not low.startswith(want):
        raise MocapError(f"expected '{label}:' line in MOTION, got {text[:40]!r}", path, line=i + 1)
    value = text.split(":", 1)[1].strip()
    if not value:
        raise MocapError(f"'{label}:' has no value", path, line=i + 1)
    return value, i


def _parse_motion(path: Path, lines: list[str], first: int, nframes: int, nchan: int) -> np.ndarray:
    """Parse the frame lines starting at line index ``first`` into ``(nframes, nchan)`` floats."""
    data = "\n".join(lines[first:])
    b = np.frombuffer(data.encode("utf-8", "replace"), dtype=np.uint8)
    if b.size:
        ws = (b == 32) | (b == 9) | (b == 10) | (b == 11) | (b == 12) | (b == 13)
        starts = np.flatnonzero(~ws & np.concatenate(([True], ws[:-1])))
        newlines = np.flatnonzero(b == 10)
        line_of_tok = np.searchsorted(newlines, starts)
        counts = np.bincount(line_of_tok, minlength=len(newlines) + 1)
    else:
        counts = np.zeros(1, dtype=np.int64)
    rows = np.flatnonzero(counts > 0)  # line offsets (from ``first``) holding data
    bad = np.flatnonzero(counts[rows] != nchan)
    if len(bad):
        r = int(rows[bad[0]])
        hint = ""
        if bad[0] == len(rows) - 1 and len(rows) <= nframes:
            hint = f"; the file looks truncated ('Frames: {nframes}' declared, {len(rows)} frame lines)"
        raise MocapError(
            f"motion line (frame {int(bad[0])}) has {int(counts[r])} values, expected {nchan} "
            f"(the HIERARCHY declares {nchan} channels){hint}",
            path,
            line=first + r + 1,
        )
    if len(rows) < nframes:
        after = first + (int(rows[-1]) + 2 if len(rows) else 1)
        raise MocapError(
            f"truncated MOTION: 'Frames: {nframes}' declared but only {len(rows)} frame lines found",
            path,
            line=min(after, len(lines)),
        )
    if len(rows) > nframes:
        raise MocapError(
            f"MOTION has {len(rows)} frame lines but 'Frames: {nframes}' is declared "
            f"(this is the first extra frame line)",
            path,
            line=first + int(rows[nframes]) + 1,
        )
    try:
        vals = np.array(data.split(), dtype=np.float64)
    except ValueError:
        for r in rows:
            for tok in lines[first + r].split():
                try:
                    float(tok)
                except ValueError:
                    raise MocapError(
                        f"motion value {tok!r} is not a number", path, line=first + int(r) + 1
                    ) from None
        raise MocapError("motion data is not numeric", path, line=first + 1) from None
    vals = vals.reshape(nframes, nchan)
    finite = np.isfinite(vals)
    if not finite.all():
        f, c = np.argwhere(~finite)[0]
        raise MocapError(
            f"motion value {vals[f, c]!r} (frame {int(f)}, channel {int(c)}) is not finite",
            path,
            line=first + int(rows[f]) + 1,
        )
    return vals


def load_bvh(path: str | Path, *, scale: float | str | None = None, fps: float | None = None) -> Motion:
    """Read a BVH file into a :class:`~datagen.mocap.motion.Motion` (metres, world Z up).

    Args:
        path: the ``.bvh`` file.
        scale: metres per file unit. ``None`` (default) = ``"auto"``: guessed from
            the rest skeleton's height (see :func:`~datagen.mocap.motion.guess_scale`;
            CMU units, 0.0254 / 0.45 = 0.056444 m, for the cgspeed files, cm for
            the Daz-friendly ones); a float (0.01 for cm); or a unit name from
            :data:`~datagen.mocap.motion.UNIT_SCALES`.
        fps: override the frame rate given by ``Frame Time``.

    Raises:
        MocapError: any malformed input; the message names the file and line.
    """
    path = Path(path)
    lines = read_lines(path)
    motion_idx = _motion_line(path, lines)
    joints = _parse_hierarchy(path, lines, motion_idx)
    nchan = sum(len(j.channels) for j in joints)
    nframes, frame_time, first = _motion_header(path, lines, motion_idx)
    vals = _parse_motion(path, lines, first, nframes, nchan)

    F = nframes
    names = [j.name for j in joints]
    parents = np.array([j.parent for j in joints], dtype=np.int64)
    offsets = np.stack([j.offset for j in joints])  # file units, Y up
    trans, rots = _joint_transforms(joints, vals, offsets, F)

    end_par = np.array([k for k, j in enumerate(joints) for _ in j.end_offsets], dtype=np.int64)
    end_off = np.array([o for j in joints for o in j.end_offsets]).reshape(-1, 3)

    unit = "given"
    if scale is None:
        scale = "auto"
    if isinstance(scale, str):
        s, unit = _resolve_scale(scale, offsets, parents, end_par, end_off, path)
    else:
        s = float(scale)
        if not (s > 0):
            raise MocapError(f"scale must be positive, got {scale!r}", path)

    A = Y_UP_TO_Z_UP
    fps_val = snap_fps(1.0 / frame_time) if fps is None else float(fps)
    return Motion(
        joint_names=names,
        parents=parents,
        offsets=offsets @ A.T * s,
        local_rotations=change_basis(rots, A),
        translations=trans @ A.T * s,
        fps=fps_val,
        source=str(path),
        scale=s,
        end_site_parents=end_par,
        end_site_offsets=end_off @ A.T * s,
        frame_ids=np.arange(F),
        format="bvh",
        channels=[tuple(j.channels) for j in joints],
        meta={"frame_time": frame_time, "unit": unit, "channel_count": nchan},
    )


def _motion_line(path: Path, lines: list[str]) -> int:
    """Index of the line that is exactly ``MOTION``; refuses a file without one."""
    motion_idx = next((i for i, ln in enumerate(lines) if ln.strip().upper() == "MOTION"), None)
    if motion_idx is None:
        # a 'MOTION' word inside a longer line still counts as a missing section
        first_tok = next((ln.split()[0] for ln in lines if ln.split()), "")
        if first_tok.upper() != "HIERARCHY":
            raise MocapError("missing HIERARCHY keyword (not a BVH file?)", path, line=1)
        raise MocapError("no MOTION section", path, line=len(lines))
    return motion_idx


def _motion_header(path: Path, lines: list[str], motion_idx: int) -> tuple[int, float, int]:
    """Read ``Frames:`` and ``Frame Time:`` after MOTION; returns ``(frames, frame time, first data line index)``."""
    frames_txt, fi = _header_value(path, lines, motion_idx, "Frames")
    try:
        nframes = int(frames_txt)
    except ValueError:
        raise MocapError(f"'Frames:' value {frames_txt!r} is not an integer", path, line=fi + 1) from None
    if nframes < 0:
        raise MocapError(f"'Frames:' value {nframes} is negative", path, line=fi + 1)
    ft_txt, ti = _header_value(path, lines, fi, "Frame Time")
    frame_time = parse_float(ft_txt.split()[0], path, ti + 1, "'Frame Time:'")
    if frame_time <= 0:
        raise MocapError(f"'Frame Time:' {frame_time} must be positive", path, line=ti + 1)
    return nframes, frame_time, ti + 1


def _joint_transforms(
    joints: list[_Joint], vals: np.ndarray, offsets: np.ndarray, F: int
) -> tuple[np.ndarray, np.ndarray]:
    """Local translations ``(F, J, 3)`` (OFFSET, or the position channels) and rotations ``(F, J, 3, 3)``."""
    J = len(joints)
    trans = np.broadcast_to(offsets, (F, J, 3)).copy()
    rots = np.empty((F, J, 3, 3))
    col = 0
    for k, j in enumerate(joints):
        rot_axes = ""
        rot_cols = []
        pos_cols = {}
        for c in j.channels:
            if c in _ROT:
                rot_axes += _ROT[c]
                rot_cols.append(col)
            else:
                pos_cols[_POS[c]] = col
            col += 1
        if pos_cols:
            t = np.zeros((F, 3))
            for axis, cc in pos_cols.items():
                t[:, axis] = vals[:, cc]
            trans[:, k] = t
        rots[:, k] = euler_product(np.deg2rad(vals[:, rot_cols]), rot_axes)
    return trans, rots


def rest_extent_units(
    offsets: np.ndarray, parents: np.ndarray, end_par: np.ndarray, end_off: np.ndarray
) -> float:
    """Vertical (source Y) extent of the rest skeleton incl. end sites, file units."""
    P = np.zeros((len(parents), 3))
    for i, p in enumerate(parents):
        P[i] = offsets[i] if p < 0 else P[p] + offsets[i]
    pts = np.concatenate([P, P[end_par] + end_off]) if len(end_par) else P
    return float(pts[:, 1].max() - pts[:, 1].min())


def _resolve_scale(
    scale: str, offsets: np.ndarray, parents: np.ndarray, end_par: np.ndarray, end_off: np.ndarray, path: Path
) -> tuple[float, str]:
    from datagen.mocap.motion import UNIT_SCALES

    key = scale.lower()
    if key == "auto":
        name, s = guess_scale(rest_extent_units(offsets, parents, end_par, end_off))
        return s, f"auto:{name}"
    if key in UNIT_SCALES:
        return UNIT_SCALES[key], key
    raise MocapError(f"unknown scale {scale!r} (a number, 'auto' or one of {', '.join(UNIT_SCALES)})", path)
