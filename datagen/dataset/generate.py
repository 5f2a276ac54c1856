"""Dataset generation driver (bpy-free): shards, resume, manifest, progress, local and Ray backends.

``generate`` renders samples ``0 .. num-1`` of a config into ``out``. Sample ``i`` belongs
to shard ``i % N``; ``shard=(I, N)`` renders only shard I. Samples whose label exists are
skipped, so rerunning a killed command completes the set (no sample missing or duplicated),
and because every sample is planned from ``hash(seed, i)``, the data do not depend on the
sharding or on resumes.

Where the rendering runs:

* ``backend="local"``, inside Blender (a bpy wheel, or ``blender -b --python
  datagen/__main__.py -- ...``): in this process;
* ``backend="local"`` from a Python without bpy: in one Blender binary process;
* ``backend="ray"``: one Ray task per shard, each running its shard in a fresh Blender
  process (memory cannot grow over a long run); a failed task is retried and resumes.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from datagen.core.blender_process import blender_command, blender_env
from datagen.core.paths import REPO_ROOT
from datagen.dataset import reader as dataset_io
from datagen.dataset.config import load_config
from datagen.dataset.layout import remove_temp_files
from datagen.dataset.sampling import resolve_clips
from datagen.dataset.writer import make_manifest, write_manifest

ENTRY = REPO_ROOT / "datagen" / "__main__.py"


class GenerateError(RuntimeError):
    """Generation cannot start or a shard failed; the message says which and why."""


def shard_indices(num: int, shard: tuple[int, int] = (0, 1)) -> list[int]:
    """Sample indices of shard ``I`` of ``N``: every i < num with i % N == I."""
    i, n = shard
    if not (n >= 1 and 0 <= i < n):
        raise ValueError(f"shard {i}/{n}: need 0 <= I < N")
    return list(range(i, num, n))


def bpy_available() -> bool:
    """Whether this process can import bpy (a bpy wheel, or inside Blender)."""
    return "bpy" in sys.modules or importlib.util.find_spec("bpy") is not None


def _check_writable(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".posesynth-write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise GenerateError(f"output directory {out} is not writable: {exc.strerror or exc}") from None


def prepare(config: str | Path, out: Path, num: int, seed: int) -> dict[str, Any]:
    """Validate the inputs, write (or check) the manifest; return the resolved config."""
    cfg = load_config(config)
    if num < 0 or seed < 0:
        raise GenerateError(f"--num and --seed must be non-negative (got {num}, {seed})")
    resolve_clips(cfg)  # an empty mocap selection fails here, before any work
    _check_writable(out)
    from datagen.dataset.parts import PART_NAMES
    from datagen.mocap import canonical_joints

    manifest_path = out / "manifest.json"
    if manifest_path.exists():
        old = dataset_io.read_manifest(out)
        if old["config"] != json.loads(json.dumps(cfg)) or old["seed"] != seed:
            raise GenerateError(f"{manifest_path}: this directory holds a dataset made with another config or "
                                "seed; use a new --out (or delete it) instead of mixing datasets")
        if old["num_samples"] != num:
            old["num_samples"] = num
            write_manifest(out, old)
        return cfg
    manifest = make_manifest(
        config=cfg, seed=seed, num_samples=num, blender_version=_blender_version(),
        joint_names=canonical_joints(), camera_models=[cfg["camera"]["model"]],
        part_names=["background", *PART_NAMES])
    write_manifest(out, manifest)
    return cfg


def _blender_version() -> str:
    if bpy_available():
        from datagen.blender import compat

        return compat.version_string()
    return "Blender binary (found at run time)"


class Progress:
    """A tqdm bar on a terminal, a progress line every few samples otherwise."""

    def __init__(self, total: int, done: int, label: str) -> None:
        self.total, self.count, self.start = total, done, time.time()
        self.tty = sys.stderr.isatty()
        self.label = label
        self.bar = None
        if self.tty:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=done, desc=label, unit="img", dynamic_ncols=True)

    def update(self, n: int = 1) -> None:
        self.count += n
        if self.bar is not None:
            self.bar.update(n)
        elif self.count == self.total or self.count % 10 == 0:
            rate = self.count / max(time.time() - self.start, 1e-9)
            print(f"[{self.label}] {self.count}/{self.total} samples ({rate:.2f}/s)", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def run_local_in_process(cfg: dict[str, Any], out: Path, seed: int, indices: Sequence[int]) -> int:
    """Render ``indices`` in this process (needs bpy); returns how many were rendered."""
    from datagen.blender.worker import run_indices

    remove_temp_files(out)
    done = len(set(dataset_io.existing_ids(out, valid_only=True)) & {f"{i:08d}" for i in indices})
    progress = Progress(len(indices), done, out.name)
    try:
        return len(run_indices(cfg, out, seed, indices, progress=lambda i, t: progress.update()))
    finally:
        progress.close()


def worker_command(config: str | Path, out: Path, num: int, seed: int, shard: tuple[int, int]) -> list[str]:
    """The Blender command that renders one shard (``blender -b --python datagen/__main__.py -- ...``)."""
    return blender_command(ENTRY, ["--config", str(config), "--out", str(out), "--num", str(num),
                                   "--seed", str(seed), "--shard", f"{shard[0]}/{shard[1]}"])


def run_shard_in_blender(config: str | Path, out: Path, num: int, seed: int, shard: tuple[int, int],
                         timeout: float | None = None) -> None:
    """Render one shard in a fresh Blender binary process; raise GenerateError if it fails."""
    import subprocess

    cmd = worker_command(config, out, num, seed, shard)
    proc = subprocess.run(cmd, env=blender_env(), cwd=str(REPO_ROOT), timeout=timeout, check=False)
    if proc.returncode != 0:
        raise GenerateError(f"shard {shard[0]}/{shard[1]}: Blender exited with status {proc.returncode}")


def run_ray(config: str | Path, out: Path, num: int, seed: int, shards: int, address: str | None = None,
            max_retries: int = 3) -> None:
    """One Ray task per shard, each a fresh Blender process; failed tasks are retried (and resume)."""
    import ray

    if not ray.is_initialized():
        # the workers import datagen from this checkout (on a real cluster, install it on every node)
        runtime_env = {"env_vars": {"PYTHONPATH": os.pathsep.join(
            p for p in (str(REPO_ROOT), os.environ.get("PYTHONPATH", "")) if p)}}
        if address:
            ray.init(address=address, runtime_env=runtime_env)
        else:
            ray.init(num_cpus=max(1, min(shards, os.cpu_count() or 1)), include_dashboard=False,
                     runtime_env=runtime_env)

    @ray.remote(max_retries=max_retries, retry_exceptions=True)
    def shard_task(i: int) -> int:
        run_shard_in_blender(config, out, num, seed, (i, shards))
        return i

    ray.get([shard_task.remote(i) for i in range(shards)])


def generate(config: str | Path, out: str | Path, num: int, seed: int = 0, shard: tuple[int, int] = (0, 1),
             backend: str = "local", workers: int | None = None, address: str | None = None) -> dict[str, Any]:
    """Render the samples of ``shard`` (all of them with the default) into ``out``; return a summary."""
    out = Path(out).resolve()
    config = str(config)
    cfg = prepare(config, out, num, seed)
    t0 = time.time()
    if backend == "ray":
        if shard != (0, 1):
            raise GenerateError("--shard and --backend ray do not mix: Ray makes its own shards")
        run_ray(config, out, num, seed, workers or max(1, (os.cpu_count() or 1)), address)
    elif backend == "local":
        indices = shard_indices(num, shard)
        if bpy_available():
            run_local_in_process(cfg, out, seed, indices)
        elif shutil.which(os.environ.get("POSESYNTH_BLENDER", "blender")):
            run_shard_in_blender(config, out, num, seed, shard)
        else:
            raise GenerateError("no bpy in this Python and no Blender binary found (install one: scripts/setup.sh)")
    else:
        raise GenerateError(f"unknown backend {backend!r} (local or ray)")
    ids = dataset_io.existing_ids(out)
    return {"out": str(out), "samples": len(ids), "seconds": time.time() - t0}
