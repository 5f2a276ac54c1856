"""What the sensor effects and the motion blur cost a dataset sample (a benchmark, not a test).

    .venv/bin/python benchmarks/sensor_cost.py [--size 256] [--render --num 4 --preset external_pinhole]

Times each bpy-free effect of :mod:`datagen.render.sensor` on a (size x size) linear image (the
Kannala-Brandt fisheye of the external_fisheye preset; median of 20 runs, milliseconds), and the whole
pipeline. With ``--render`` it also renders ``--num`` samples of the preset at its own size and
samples, each without and with motion blur (``shutter_s`` 0.04 s), alternating on one
:class:`datagen.blender.scene.SampleStage`, and prints the median ``render_call_s`` of each (the
blurred one includes its unblurred 1-sample label render). Wall time: run it on an idle machine.
"""

from __future__ import annotations

import argparse
import copy
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def _ms(fn, repeats: int = 20) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000.0 * statistics.median(times)


def effects(size: int) -> None:
    """Print the milliseconds of each effect and of the whole pipeline at ``size`` x ``size``."""
    import numpy as np

    from datagen.core.cameras import KannalaBrandt
    from datagen.render import sensor
    from datagen.render.conversions import linear_to_srgb8

    f = size / np.pi  # 180 degrees over the image width
    model = KannalaBrandt(fx=f, fy=f, cx=(size - 1) / 2, cy=(size - 1) / 2, k=[0.02, 0.0], width=size,
                          height=size, fov_deg=190.0)
    x = np.random.default_rng(0).uniform(0, 0.8, (size, size, 3)).astype(np.float32)
    rho = sensor.normalised_radius(model)
    rng = np.random.default_rng(1)
    srgb = linear_to_srgb8(x)
    p = sensor.SensorParams(exposure_ev=0.5, white_balance_k=4500.0, tint=0.02, vignetting=0.3,
                            chromatic_aberration_px=0.8, noise_gain=1e-3, read_noise=2e-3, jpeg_quality=80, seed=3)
    rows = {
        "exposure": lambda: sensor.exposure(x, 0.5),
        "vignetting (radius incl.)": lambda: sensor.vignetting(x, sensor.normalised_radius(model), 0.3),
        "vignetting (radius given)": lambda: sensor.vignetting(x, rho, 0.3),
        "chromatic aberration": lambda: sensor.chromatic_aberration(x, (model.cx, model.cy), size / 2, 0.8),
        "noise": lambda: sensor.sensor_noise(x, 1e-3, 2e-3, rng),
        "white balance": lambda: sensor.white_balance(x, 4500.0, 0.02),
        "sRGB 8-bit": lambda: linear_to_srgb8(x),
        "JPEG q80 encode+decode": lambda: sensor.jpeg(srgb, 80),
        "whole pipeline (all on)": lambda: sensor.apply_sensor(x, p, model, rho < 1),
    }
    print(f"sensor effects on {size}x{size} (median of 20, ms):")
    for name, fn in rows.items():
        print(f"  {name:28s} {_ms(fn):7.2f}")


def blur_cost(preset: str, num: int) -> None:
    """Print the median render seconds of ``num`` samples without and with motion blur."""
    from datagen.blender.scene import SampleStage
    from datagen.blender.worker import render_sample
    from datagen.dataset.config import load_config
    from datagen.dataset.sampling import plan_sample, resolve_clips

    cfg = load_config(preset)
    clips = resolve_clips(cfg)
    stage = SampleStage()
    times: dict[str, list[float]] = {"sharp": [], "blur": []}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(num + 1):  # the first pair warms up (templates, kernels)
            plan = plan_sample(cfg, clips, 11, i)
            plan["sensor"]["params"] = {}
            for name, shutter in (("sharp", 0.0), ("blur", 0.04)):
                p = copy.deepcopy(plan)
                p["id"], p["sensor"]["shutter_s"] = f"{i}_{name}", shutter
                t = render_sample(cfg, p, Path(tmp), stage)
                if i:
                    times[name].append(t["render_call_s"])
    r = cfg["render"]
    print(f"{preset} {r['width']}x{r['height']} {r['samples']} spp, median render_call_s of {num}:")
    for name, ts in times.items():
        print(f"  {name:6s} {statistics.median(ts):6.2f} s   ({', '.join(f'{t:.2f}' for t in ts)})")


def main(argv: list[str] | None = None) -> None:
    """Run the benchmark (module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--render", action="store_true")
    parser.add_argument("--num", type=int, default=4)
    parser.add_argument("--preset", default="external_pinhole")
    args = parser.parse_args(argv)
    effects(args.size)
    if args.render:
        blur_cost(args.preset, args.num)


if __name__ == "__main__":
    main()
