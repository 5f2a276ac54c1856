"""Dataset generation driver (bpy-free): shards, resume, manifest, progress, local and Ray backends.

``generate`` renders samples ``0 .. num-1`` of a config into ``out``. Sample ``i`` belongs
to shard ``i % N``; ``shard=(I, N)`` renders only shard I. With ``sequence.length = L > 1``
(:mod:`datagen.dataset.sequences`) ``num`` counts frames, a multiple of L, and whole sequences are
sharded: sequence ``q`` (frames ``q L .. q L + L - 1``) belongs to shard ``q % N``. Samples whose label exists are
skipped, so rerunning a killed command completes the set (no sample missing or duplicated),
and because every sample is planned from ``hash(seed, i)``, the data do not depend on the
sharding or on resumes.

Where the rendering runs:

* ``backend="local"``, inside Blender (a bpy wheel, or ``blender -b --python
  datagen/__main__.py -- ...``): in this process;
* ``backend="local"`` from a Python without bpy: in one Blender binary process;
* ``backend="ray"``: one Ray task per shard, each running its shard in a fresh Blender
  process (memory cannot grow over a long run); a failed task is retried and resumes.

What the terminal shows (:mod:`datagen.dataset.console`): the path of Blender's log (one per
shard, in ``OUT/logs/``, where all of Blender's own output goes), the render device, one
progress bar over all the samples of the run (counted from the labels on disk when other
processes render), each distinct warning once, and the summary.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from datagen.core.blender_process import blender_command, blender_env, redirect_output, redirect_output_at_exit
from datagen.core.paths import REPO_ROOT
from datagen.dataset import console
from datagen.dataset import reader as dataset_io
from datagen.dataset.config import content_config, load_config
from datagen.dataset.layout import remove_temp_files
from datagen.dataset.sampling import resolve_clips
from datagen.dataset.sequences import sequence_length, shard_sequences
from datagen.dataset.writer import make_manifest, write_manifest

ENTRY = REPO_ROOT / "datagen" / "__main__.py"


class GenerateError(RuntimeError):
    """Generation cannot start or a shard failed; the message says which and why."""


class WorkerInputError(GenerateError, ValueError):
    """A worker process refused its input before rendering (bad config, no GPU for ``render.device = "gpu"``)."""


#: Config overrides from the command line: {section: {key: value}} (``--sequence-length`` and ``--sequence-step``).
Overrides = dict[str, dict[str, Any]]


def shard_indices(num: int, shard: tuple[int, int] = (0, 1), length: int = 1) -> list[int]:
    """Sample indices of shard ``I`` of ``N``: every i < num with i % N == I; with sequences of ``length`` > 1
    frames, the frames of every sequence q with q % N == I."""
    i, n = shard
    if not (n >= 1 and 0 <= i < n):
        raise ValueError(f"shard {i}/{n}: need 0 <= I < N")
    if length > 1:
        return shard_sequences(num, length, shard)
    return list(range(i, num, n))


def override_args(overrides: Overrides | None) -> list[str]:
    """The command-line options that give ``overrides`` to a worker process."""
    seq = (overrides or {}).get("sequence", {})
    return [a for key in ("length", "step") if key in seq for a in (f"--sequence-{key}", str(seq[key]))]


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


def prepare(config: str | Path, out: Path, num: int, seed: int, overrides: Overrides | None = None) -> dict[str, Any]:
    """Validate the inputs, write (or check) the manifest; return the resolved config."""
    cfg = load_config(config, overrides)
    if num < 0 or seed < 0:
        raise GenerateError(f"--num and --seed must be non-negative (got {num}, {seed})")
    if num % sequence_length(cfg):
        raise ValueError(f"--num {num} counts frames: it must be a multiple of the sequence length "
                         f"{sequence_length(cfg)} (sequence.length, --sequence-length)")
    resolve_clips(cfg)  # an empty mocap selection fails here, before any work
    _check_writable(out)
    from datagen.dataset.parts import PART_NAMES
    from datagen.mocap import canonical_joints

    manifest_path = out / "manifest.json"
    if manifest_path.exists():
        old = dataset_io.read_manifest(out)
        if content_config(old["config"]) != content_config(json.loads(json.dumps(cfg))) or old["seed"] != seed:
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


def _done(out: Path, ids: set[str]) -> int:
    return len(set(dataset_io.existing_ids(out, valid_only=True)) & ids)


def _ids(indices: Sequence[int]) -> set[str]:
    return {f"{i:08d}" for i in indices}


def run_local_in_process(cfg: dict[str, Any], out: Path, seed: int, indices: Sequence[int],
                         shard: tuple[int, int] = (0, 1)) -> int:
    """Render ``indices`` in this process (needs bpy); returns how many were rendered.

    Blender's output goes to the shard's log; the terminal gets the progress bar, the device
    and each warning once. The shard's status file records the device, warnings and errors.
    """
    from datagen.blender.render_setup import resolve_device
    from datagen.blender.sequence_render import run_sequences
    from datagen.blender.worker import run_indices

    run = run_sequences if sequence_length(cfg) > 1 else run_indices  # sequences: one scene build each

    remove_temp_files(out)
    log = console.log_path(out, shard)
    print(f"Blender log: {log}", file=sys.stderr, flush=True)
    done = _done(out, _ids(indices))
    redirect_output_at_exit(log)  # bpy's own teardown lines go to the log too
    with redirect_output(log) as terminal:
        progress = console.Progress(len(indices), done, out.name, stream=terminal)
        seen: list[str] = []

        def report(line: str) -> None:  # on the terminal, and in the status file for a parent process
            progress.message(line)
            console.write_status(out, shard, warnings=list(seen))

        try:
            with console.warnings_once(report, seen):
                try:
                    device = resolve_device(cfg["render"]["device"], cfg["render"]["gpu_backend"])
                except ValueError as exc:
                    console.write_status(out, shard, error=str(exc), warnings=list(seen))
                    raise
                progress.message(f"rendering on {device.describe()}")
                console.write_status(out, shard, device=device.to_dict(), device_text=device.describe(),
                                     blender=_blender_version(), error=None)
                try:
                    rendered = run(cfg, out, seed, indices, progress=lambda i, t: progress.update(),
                                           device=device)
                except ValueError as exc:  # bad input found in Blender (e.g. a body.files character): exit 2
                    console.write_status(out, shard, error=str(exc), warnings=list(seen))
                    raise
                finally:
                    console.write_status(out, shard, warnings=list(seen))
            return len(rendered)
        finally:
            progress.close()


def worker_command(config: str | Path, out: Path, num: int, seed: int, shard: tuple[int, int],
                   overrides: Overrides | None = None) -> list[str]:
    """The Blender command that renders one shard (``blender -b --python datagen/__main__.py -- ...``)."""
    return blender_command(ENTRY, ["--config", str(config), "--out", str(out), "--num", str(num),
                                   "--seed", str(seed), "--shard", f"{shard[0]}/{shard[1]}",
                                   *override_args(overrides)])


def start_shard_in_blender(config: str | Path, out: Path, num: int, seed: int,
                           shard: tuple[int, int], overrides: Overrides | None = None) -> subprocess.Popen[bytes]:
    """Start one shard in a fresh Blender binary process, its output appended to the shard's log."""
    log = console.log_path(out, shard)
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "ab") as stream:
        return subprocess.Popen(worker_command(config, out, num, seed, shard, overrides), env=blender_env(),
                                cwd=str(REPO_ROOT), stdout=stream, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)


def check_shard(out: Path, shard: tuple[int, int], returncode: int) -> None:
    """Raise the error of a finished shard process: WorkerInputError (exit 2) or GenerateError."""
    if returncode == 0:
        return
    status = console.read_status(console.status_path(out, shard))
    where = f"shard {shard[0]}/{shard[1]}"
    if returncode == 2 and status.get("error"):
        raise WorkerInputError(f"{where}: {status['error']}")
    raise GenerateError(f"{where}: Blender exited with status {returncode}; its log: "
                        f"{console.log_path(out, shard)}")


def run_shard_in_blender(config: str | Path, out: Path, num: int, seed: int, shard: tuple[int, int],
                         timeout: float | None = None, progress: console.Progress | None = None,
                         overrides: Overrides | None = None) -> None:
    """Render one shard in a fresh Blender binary process; raise GenerateError if it fails.

    With ``progress``, the bar follows the shard's labels on disk while it runs.
    """
    proc = start_shard_in_blender(config, out, num, seed, shard, overrides)
    ids = _ids(shard_indices(num, shard, sequence_length(load_config(config, overrides))))
    t_end = None if timeout is None else time.time() + timeout
    try:
        while proc.poll() is None:
            if t_end is not None and time.time() > t_end:
                proc.kill()
                proc.wait()
                raise GenerateError(f"shard {shard[0]}/{shard[1]}: timed out after {timeout:g} s")
            if progress is not None:
                progress.set(_done(out, ids))
                report_statuses(out, progress)  # the device and warnings as soon as the worker says them
            time.sleep(0.5)
    except BaseException:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        raise
    if progress is not None:
        progress.set(_done(out, ids))
    check_shard(out, shard, proc.returncode)


def report_statuses(out: Path, progress: console.Progress) -> None:
    """Print the devices and warnings the shards' status files record (each distinct line once)."""
    for status in console.all_statuses(out):
        if status.get("device_text"):
            progress.message(f"rendering on {status['device_text']}")
        for text in status.get("warnings") or []:
            progress.message(f"warning: {text}")


def record_devices(out: Path) -> None:
    """Write the render devices of every shard's status into the manifest (``render_devices``)."""
    devices = [s["device"] for s in console.all_statuses(out) if s.get("device")]
    if not devices:
        return
    manifest = dataset_io.read_manifest(out)
    unique = [dict(t) for t in dict.fromkeys(tuple(sorted((k, json.dumps(v)) for k, v in d.items()))
                                             for d in devices)]
    manifest["render_devices"] = [{k: json.loads(v) for k, v in d.items()} for d in unique]
    write_manifest(out, manifest)


def run_ray(config: str | Path, out: Path, num: int, seed: int, shards: int, address: str | None = None,
            max_retries: int = 3, overrides: Overrides | None = None) -> None:
    """One Ray task per shard, each a fresh Blender process; failed tasks are retried (and resume).

    Workers' output goes to their shards' logs (not forwarded to this terminal); the bar counts
    the labels of all shards on disk.
    """
    import ray

    if not ray.is_initialized():
        # the workers import datagen from this checkout (on a real cluster, install it on every node)
        runtime_env = {"env_vars": {"PYTHONPATH": os.pathsep.join(
            p for p in (str(REPO_ROOT), os.environ.get("PYTHONPATH", "")) if p)}}
        if address:
            ray.init(address=address, runtime_env=runtime_env, log_to_driver=False, logging_level="WARNING")
        else:
            ray.init(num_cpus=max(1, min(shards, os.cpu_count() or 1)), include_dashboard=False,
                     runtime_env=runtime_env, log_to_driver=False, logging_level="WARNING")

    @ray.remote(max_retries=max_retries, retry_exceptions=True)
    def shard_task(i: int) -> int:
        run_shard_in_blender(config, out, num, seed, (i, shards), overrides=overrides)
        return i

    ids = _ids(range(num))
    progress = console.Progress(num, _done(out, ids), out.name)
    try:
        pending = [shard_task.remote(i) for i in range(shards)]
        while pending:
            ready, pending = ray.wait(pending, timeout=0.5)
            ray.get(ready)
            progress.set(_done(out, ids))
            report_statuses(out, progress)
        progress.set(_done(out, ids))
        report_statuses(out, progress)
    finally:
        progress.close()


def generate(config: str | Path, out: str | Path, num: int, seed: int = 0, shard: tuple[int, int] = (0, 1),
             backend: str = "local", workers: int | None = None, address: str | None = None,
             overrides: Overrides | None = None) -> dict[str, Any]:
    """Render the samples of ``shard`` (all of them with the default) into ``out``; return a summary.

    ``overrides`` replace config values ({section: {key: value}}; the CLI's ``--sequence-length``)."""
    out = Path(out).resolve()
    config = str(config)
    cfg = prepare(config, out, num, seed, overrides)
    t0 = time.time()
    if backend == "ray":
        if shard != (0, 1):
            raise GenerateError("--shard and --backend ray do not mix: Ray makes its own shards")
        run_ray(config, out, num, seed, workers or max(1, (os.cpu_count() or 1)), address, overrides=overrides)
    elif backend == "local":
        indices = shard_indices(num, shard, sequence_length(cfg))
        if bpy_available():
            run_local_in_process(cfg, out, seed, indices, shard)
        elif shutil.which(os.environ.get("POSESYNTH_BLENDER", "blender")):
            print(f"Blender log: {console.log_path(out, shard)}", file=sys.stderr, flush=True)
            progress = console.Progress(len(indices), _done(out, _ids(indices)), out.name)
            try:
                run_shard_in_blender(config, out, num, seed, shard, progress=progress, overrides=overrides)
                report_statuses(out, progress)
            finally:
                progress.close()
        else:
            raise GenerateError("no bpy in this Python and no Blender binary found (install one: scripts/setup.sh)")
    else:
        raise GenerateError(f"unknown backend {backend!r} (local or ray)")
    record_devices(out)
    ids = dataset_io.existing_ids(out)
    return {"out": str(out), "samples": len(ids), "seconds": time.time() - t0}
