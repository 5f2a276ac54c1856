"""Reading a checkpoint pair, ``NAME.pt`` (tensors and plain values) + ``NAME.json`` (metadata), safely.

Both estimators' torch models are stored this way (:mod:`pipeline.fisheye.train`,
:mod:`pipeline.selfocc.front_end.part_detector`). The ``.pt`` is read with ``torch.load(weights_only=True)``
(no code from the file runs); every problem raises the caller's error class with a message that
names the file: missing files, unreadable JSON, a wrong ``format``, a truncated or corrupt ``.pt``,
missing keys, an unsupported ``version``.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch


def checkpoint_json_path(path: str | Path, error: type[Exception] = ValueError) -> Path:
    """``NAME.json``, the metadata next to the checkpoint ``NAME.pt`` (the one rule of both estimators).

    Any checkpoint file name but a ``.json`` is accepted (the ``.json`` is the other half of the pair).
    """
    path = Path(path)
    if path.suffix == ".json":
        raise error(f"{path}: give the checkpoint's .pt file; the .json sits next to it")
    return path.with_suffix(".json")


def read_checkpoint_pair(path: str | Path, fmt: str, version: int, required: Sequence[str],
                         error: type[Exception], what: str, map_location: str | torch.device = "cpu",
                         json_path: Path | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(meta, state)`` of ``path`` (.pt) and its JSON (``json_path``, default :func:`checkpoint_json_path`).

    ``fmt`` / ``version``: the ``format`` both files must carry and the ``version`` the ``.pt`` must
    have; ``required``: keys the ``.pt`` dict must hold; ``what``: how messages name the model
    ("fisheye", "part-detector").
    """
    path = Path(path)
    jpath = json_path if json_path is not None else checkpoint_json_path(path, error)
    if not path.is_file():
        raise error(f"{path}: {what} checkpoint file not found")
    if not jpath.is_file():
        raise error(f"{jpath}: checkpoint config not found (it must sit next to {path.name})")
    try:
        meta = json.loads(jpath.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise error(f"{jpath}: not a readable JSON checkpoint config: {exc}") from None
    if not isinstance(meta, dict) or meta.get("format") != fmt:
        raise error(f"{jpath}: not a {what} checkpoint config (format must be {fmt!r})")
    try:
        state = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises RuntimeError, EOFError, UnpicklingError, zip errors...
        raise error(f"{path}: cannot read the checkpoint (truncated or corrupt file?): "
                    f"{type(exc).__name__}: {exc}") from None
    if not isinstance(state, dict) or state.get("format") != fmt:
        raise error(f"{path}: not a {what} checkpoint (no format {fmt!r})")
    missing = [k for k in required if k not in state]
    if missing:
        raise error(f"{path}: checkpoint lacks {missing}")
    if state.get("version") != version:
        raise error(f"{path}: checkpoint version {state.get('version')} is not supported "
                    f"(this code reads version {version})")
    return meta, state


__all__ = ["checkpoint_json_path", "read_checkpoint_pair", "reject_unknown_fields"]


def reject_unknown_fields(cls: type, data: Any) -> None:
    """Raise ValueError naming ``data``'s keys that are not fields of the dataclass ``cls`` (configs read back)."""
    import dataclasses

    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(f"{cls.__name__}: unknown field(s) {unknown}; valid: {', '.join(sorted(names))}")
