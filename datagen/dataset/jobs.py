"""Dataset jobs started from the add-on (bpy-free): the job's config TOML, the Blender worker process, its progress."""

from __future__ import annotations

import json
import math
import os
import subprocess
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

# --------------------------------------------------------------------------- dataset jobs (bpy-free)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"config value {value!r} is not finite")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a valid TOML basic string
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):  # an inline table (e.g. body.shape); keys are bare identifiers
        return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"config value {value!r} cannot be written as TOML")


def config_toml(cfg: Mapping[str, Mapping[str, Any]]) -> str:
    """A resolved dataset config (sections of scalars, lists and inline tables) as TOML text."""
    lines = []
    for section, values in cfg.items():
        lines.append(f"[{section}]")
        lines += [f"{key} = {_toml_value(v)}" for key, v in values.items()]
        lines.append("")
    return "\n".join(lines)


def _label_count(out: Path) -> int:
    folder = out / "labels"
    if not folder.is_dir():
        return 0
    return sum(1 for p in folder.iterdir() if p.suffix == ".json" and not p.name.startswith("."))


@dataclass
class DatasetJob:
    """A dataset rendering in a separate Blender process (``blender -b --python datagen/__main__.py``).

    Attributes:
        out: the dataset folder; num: samples asked for; command: the argument list (no shell);
        config: the TOML config file written for it (temporary folder); log: the process's stdout +
        stderr (temporary folder); :meth:`cleanup` removes both.
    """

    out: Path
    num: int
    command: list[str]
    config: Path
    log: Path
    process: subprocess.Popen = field(repr=False)
    cancelled: bool = False

    def done(self) -> int:
        """Samples finished so far (label files in ``out/labels``)."""
        return _label_count(self.out)

    def fraction(self) -> float:
        """Progress in [0, 1]."""
        return min(1.0, self.done() / self.num) if self.num else 1.0

    def poll(self) -> int | None:
        """The process's exit status, or None while it runs."""
        return self.process.poll()

    def wait(self, timeout: float | None = None) -> int:
        """Wait for the process; returns its exit status."""
        return self.process.wait(timeout=timeout)

    def cancel(self) -> None:
        """Stop the process (terminate, then kill after 5 s); finished samples stay (a rerun resumes)."""
        self.cancelled = True
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()

    def cleanup(self) -> None:
        """Remove the temporary config, and the log unless the process failed (call when it has ended)."""
        self.config.unlink(missing_ok=True)
        if self.process.poll() == 0:
            self.log.unlink(missing_ok=True)

    def log_tail(self, lines: int = 5) -> str:
        """The last ``lines`` lines of the process's output."""
        try:
            text = self.log.read_text(encoding="utf-8", errors="replace")
        except OSError:
            return ""
        return "\n".join(text.strip().splitlines()[-lines:])


def dataset_config(preset: str, width: int | None = None, height: int | None = None, samples: int | None = None,
                   clips: Sequence[str] | None = None, bodies: Sequence[str] | None = None) -> dict[str, Any]:
    """The resolved config of ``preset`` (name or TOML file) with the panel's overrides (validated)."""
    from datagen.dataset.config import load_config, validate

    cfg = load_config(preset)
    if width:
        cfg["render"]["width"] = int(width)
    if height:
        cfg["render"]["height"] = int(height)
    if samples:
        cfg["render"]["samples"] = int(samples)
    if clips:
        cfg["motion"]["clips"] = [str(Path(c).expanduser().resolve()) for c in clips]
        cfg["motion"]["exclude"] = []
    if bodies:
        cfg["body"]["kinds"] = list(bodies)
    return validate(cfg, f"preset {preset}")


def start_dataset_job(cfg: Mapping[str, Any], out: str | Path, num: int, seed: int = 0, blender: str | None = None,
                      data_dir: str | Path | None = None) -> DatasetJob:
    """Start rendering ``num`` samples of ``cfg`` into ``out`` in a Blender process; return the job.

    ``blender``: the Blender executable (default :func:`datagen.core.blender_process.find_blender`);
    ``data_dir``: the data directory passed as ``$POSESYNTH_DATA_DIR``. The command is
    ``datagen.dataset.generate.worker_command``'s (one shard of one), with this Blender.
    """
    from datagen.core.blender_process import blender_command, blender_env, find_blender
    from datagen.core.paths import DATA_DIR_ENV, REPO_ROOT
    from datagen.dataset.generate import ENTRY

    out = Path(out).expanduser().resolve()
    out.mkdir(parents=True, exist_ok=True)
    fd, cfg_name = tempfile.mkstemp(prefix="posesynth_dataset_", suffix=".toml")
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(config_toml(cfg))
    args = ["--config", cfg_name, "--out", str(out), "--num", str(int(num)), "--seed", str(int(seed)),
            "--shard", "0/1"]
    command = blender_command(ENTRY, args, blender=blender or find_blender())
    env = blender_env()
    env.pop("PYTHONHOME", None)
    if data_dir:
        env[DATA_DIR_ENV] = str(data_dir)
    fd, log_name = tempfile.mkstemp(prefix="posesynth_dataset_", suffix=".log")
    log = Path(log_name)
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        proc = subprocess.Popen(command, env=env, cwd=str(REPO_ROOT), stdout=fh, stderr=subprocess.STDOUT)
    return DatasetJob(out=out, num=int(num), command=command, config=Path(cfg_name), log=log, process=proc)

__all__ = [
    "DatasetJob",
    "dataset_config",
    "start_dataset_job",
]
