"""Every command line of the README runs, as a user would run it, at a tiny size.

The commands come from README.md itself (every ```bash block: ``\\`` continuations joined,
``# comments`` stripped, blank lines skipped; tests/readme_commands.py). Each runs with
``subprocess.run(argv, cwd=REPO_ROOT, env=clean_env)`` (no shell; the environment without
PYTHONPATH and POSESYNTH_*, POSESYNTH_DATA_DIR kept), in README order, sharing one tmp root: a
README ``out/ego`` is ``TMP/out/ego`` (likewise ``runs/`` and ``dist/``), so later commands read
what earlier ones wrote, and the checkout's own files (the README's out/... paths, models/,
docs/*_report) stay untouched (the last test checks). ``../shared/data/`` becomes
``$POSESYNTH_DATA_DIR`` when that is set.

Every README command must match exactly one entry of TABLE below, and every entry exactly one
README command; a README command without an entry fails ``test_every_readme_command_has_one_entry``.
The only commands not run are the two in EXCLUDED (``bash scripts/demo.sh`` / ``test.sh``: CI runs them).

Adding a README command: add a ``Cmd`` to TABLE at its place in README order::

    Cmd("<a prefix of the command as the README writes it>",
        set={"--num": "1"},                   # replace the value of options the line has
        add=["--steps", "2"],                 # append options (only ones the line lacks)
        check=lambda r: _labels(r, "out/x", 1)),  # r.path("out/x" or "{tmp}/y"), r.proc.stdout, r.output

Rewrites may only make a command smaller (sizes, step counts, sample counts) or move its outputs
into the tmp root (``{tmp}`` in a value is that root): never another program or subcommand. If a
command has no option to make it small, add one to its CLI. ``check`` runs after the exit status is
found to be 0; it asserts on the files the command wrote or on what it printed. The printed text
of a README command (the ``key`` to use) is what ``test_every_readme_command_has_one_entry``
reports for a command without an entry. Run: ``.venv/bin/python -m pytest tests/test_readme_commands.py``.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.data_sample import SELFOCC_TRAIN_CLIPS
from tests.readme_commands import (
    REPO_ROOT,
    Cmd,
    ReadmeCommand,
    Run,
    parse_commands,
    readme_commands,
    relocate,
    run_command,
)

#: README commands this test does not run, with why (exact command text).
EXCLUDED = {
    "bash scripts/demo.sh": "the demo: run by CI (and tests/test_demo.py runs the demo itself)",
    "bash scripts/test.sh": "the test suite, which contains this test: run by CI",
}


# --------------------------------------------------------------------------- checks


def _labels(r: Run, dataset: str, n: int) -> None:
    from datagen.dataset.reader import existing_ids, read_manifest, verify_dataset

    root = r.path(dataset)
    read_manifest(root)
    assert len(existing_ids(root, valid_only=True)) == n, r.output[-2000:]
    assert verify_dataset(root) == []


def _sequences(r: Run, dataset: str, n: int) -> None:
    import cv2

    _labels(r, dataset, n)
    cap = cv2.VideoCapture(str(r.path(f"{dataset}/sequences/seq000000.mp4")))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == n


def _png(r: Run, path: str) -> None:
    import cv2

    img = cv2.imread(str(r.path(path)))
    assert img is not None and img.size > 0 and img.std() > 0, f"{path}: not a drawn PNG"


def _coco(r: Run) -> None:
    from pycocotools.coco import COCO

    path = r.path("out/ego_coco.json")
    data = json.loads(path.read_text())
    assert len(data["images"]) == 1 and len(data["annotations"]) == 1
    assert len(COCO(str(path)).getAnnIds()) == 1


def _estimate(r: Run, path: str, estimator: str, **fields: object) -> None:
    from datagen.dataset.estimate_file import read_estimate

    est = read_estimate(r.path(path))
    assert est["estimator"].startswith(estimator), est["estimator"]
    assert len(est["joints_3d_cam"]) == len(est["joint_names"])
    for key, value in fields.items():
        assert est[key] == value, (key, est[key])


def _sequence(r: Run, path: str, estimator: str, frames: int) -> None:
    from datagen.dataset.sequence_file import read_sequence

    seq = read_sequence(r.path(path))
    assert seq["estimator"] == estimator and seq["frame_count"] == frames, (seq["estimator"], seq["frame_count"])


def _checkpoint(r: Run, path: str, kind: str) -> None:
    from pipeline.fisheye.checkpoint import load_model

    _, data = load_model(r.path(path))
    assert data.kind == kind


def _files(*paths: str) -> object:
    def check(r: Run) -> None:
        missing = [p for p in paths if not r.path(p).is_file()]
        assert not missing, f"not written: {missing}"
    return check


def _gpu_recipe(r: Run) -> None:
    """The GPU recipe's CPU dry run: renders, trains, evaluates every setting, exports a loadable model."""
    from pipeline.fisheye.checkpoint import load_model

    out = r.path("out/gpu_recipe")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["test_samples"] == 2 and summary["train_samples"] == 4 and summary["device"] == "cpu", summary
    assert set(summary["mpjpe_mm"]) == {"paper", "no_ac", "ac_l2", "frac80"}
    model, _ = load_model(out / "fisheye_r50.pt", kind="full")
    assert tuple(model.config.image_size) == (64, 64) and (out / "report" / "report.md").is_file()


def _printed(*texts: str) -> object:
    def check(r: Run) -> None:
        for t in texts:
            assert t in r.output, f"{t!r} not in the output:\n{r.output[-2000:]}"
    return check


# --------------------------------------------------------------------------- the table (README order)

TINY_RECIPE = ["--image-size", "64", "--deconv-channels", "16", "--hidden", "64", "--pretrain-steps", "1",
               "--pretrain-batch", "2", "--image-steps", "1", "--image-batch", "2", "--head-steps", "1",
               "--head-batch", "2", "--pretrain-bodies", "2", "--pretrain-clips", "mocap/cmu_bvh_mb/01_01.bvh"]
TINY_TRAIN = ["--steps", "1", "--workers", "0", "--no-progress"]  # + "--batch-size": 2 per process (BatchNorm)

TABLE = [
    # the data directory (read only)
    Cmd(".venv/bin/python -m datagen.data where", check=_printed("data directory:", "complete:     yes")),
    Cmd(".venv/bin/python -m datagen.data verify --quick", check=_printed("all", "files present")),
    # datasets
    Cmd(".venv/bin/python -m datagen --config egocentric_fisheye --out out/ego", set={"--num": "1"},
        check=lambda r: _labels(r, "out/ego", 1)),
    Cmd(".venv/bin/python -m datagen --config egocentric_fisheye_sequences --out out/ego_seq",
        set={"--num": "3", "--sequence-length": "3"}, check=lambda r: _sequences(r, "out/ego_seq", 3)),
    # Debian's Blender has no numpy of its own: the entry script finds the project's .venv itself.
    Cmd("blender -b --python datagen/__main__.py -- --config external_pinhole --out out/ext", set={"--num": "1"},
        check=lambda r: _labels(r, "out/ext", 1)),
    Cmd(".venv/bin/python -m datagen --config external_fisheye --out out/fe", set={"--num": "1"},
        add=["--workers", "1"], check=lambda r: _labels(r, "out/fe", 1)),
    Cmd(".venv/bin/python -m datagen.contact_sheet out/ego --out out/ego_sheet.png", add=["--n", "1"],
        check=lambda r: _png(r, "out/ego_sheet.png")),
    Cmd(".venv/bin/python -m datagen.coco out/ego --out out/ego_coco.json", check=_coco),
    Cmd(".venv/bin/python ../shared/tools/check_dataset.py out/ego", check=_printed("1 labels", "OK")),
    # estimator B
    Cmd(".venv/bin/python -m pipeline estimate --estimator fisheye --image out/ego/images/00000000.png",
        check=lambda r: _estimate(r, "out/ego.estimate.json", "fisheye")),
    Cmd(".venv/bin/python -m pipeline estimate --estimator fisheye --image out/ego/images --out",
        add=["--no-progress"], check=lambda r: _estimate(r, "out/ego_estimates/00000000.estimate.json", "fisheye")),
    Cmd(".venv/bin/python -m datagen.cli.video out/ego/images", check=_files("out/ego.mp4")),
    Cmd(".venv/bin/python -m pipeline estimate --estimator fisheye --image out/ego.mp4", add=["--no-progress"],
        check=lambda r: _sequence(r, "out/ego.sequence.json", "fisheye", 1)),
    Cmd(".venv/bin/python scripts/video_sheet.py --sequence out/ego.sequence.json",
        check=lambda r: _png(r, "out/ego_strip.png")),
    Cmd(".venv/bin/python -m datagen.cli.video out/ext/images", check=_files("out/ext.mp4")),
    Cmd(".venv/bin/python -m pipeline estimate --estimator selfocc --image out/ext.mp4", add=["--no-progress"],
        check=lambda r: _sequence(r, "out/ext.sequence.json", "selfocc", 1)),
    Cmd(".venv/bin/python benchmarks/video_throughput.py", add=["--frames", "6", "--size", "64"],
        check=_printed("frames/s end to end")),
    Cmd(".venv/bin/python -m datagen --config pipeline/fisheye/datasets/test.toml --out out/ego_test",
        set={"--num": "1"}, check=lambda r: _labels(r, "out/ego_test", 1)),
    Cmd(".venv/bin/python -m pipeline evaluate --estimator fisheye --data out/ego_test", add=["--workers", "0"],
        check=_printed("MPJPE", "over 1 samples")),
    Cmd(".venv/bin/python -m pipeline train --estimator fisheye --data mocap --out runs/lift.pt",
        add=[*TINY_TRAIN, "--batch-size", "2"], check=lambda r: _checkpoint(r, "runs/lift.pt", "lifting")),
    Cmd(".venv/bin/python -m pipeline train --estimator fisheye --data out/ego --init-lifting runs/lift.pt",
        add=[*TINY_TRAIN, "--batch-size", "2", "--backbone", "18"],
        check=lambda r: _checkpoint(r, "runs/full.pt", "full")),
    Cmd(".venv/bin/torchrun --standalone --nproc_per_node 4 -m pipeline train --estimator fisheye",
        set={"--nproc_per_node": "2"},  # --device cpu: Gloo on CPUs, so 2 processes do not need 2 GPUs
        add=[*TINY_TRAIN, "--batch-size", "4", "--backbone", "18", "--device", "cpu"],
        check=lambda r: _checkpoint(r, "runs/full_ddp.pt", "full")),
    Cmd(".venv/bin/python -m datagen --config pipeline/fisheye/datasets/train_randomised.toml --out "
        "out/ego_train_rand", set={"--num": "2"},
        check=lambda r: _labels(r, "out/ego_train_rand", 2)),  # heads train on batches of 2
    Cmd(".venv/bin/python -m pipeline.fisheye.experiment --train out/ego_train_rand --test out/ego_test",
        add=["--work", "{tmp}/out/fisheye_work", "--checkpoint", "{tmp}/fisheye.pt", "--report",
             "{tmp}/fisheye_report", *TINY_RECIPE, "--no-progress"],
        check=_files("{tmp}/fisheye.pt", "{tmp}/fisheye_report/report.md", "{tmp}/fisheye_report/results.csv")),
    Cmd(".venv/bin/python scripts/gpu_recipe.py --out out/gpu_recipe", add=["--dry-run"], check=_gpu_recipe),
    # estimator A
    Cmd(".venv/bin/python -m pipeline estimate --estimator selfocc --image images/mpii/",
        check=lambda r: _estimate(r, "out/photo.estimate.json", "selfocc", camera_assumed=True)),
    Cmd(".venv/bin/python -m datagen --config pipeline/selfocc/datasets/test.toml --out out/selfocc_test",
        set={"--num": "1"}, check=lambda r: _labels(r, "out/selfocc_test", 1)),
    Cmd(".venv/bin/python -m pipeline estimate --estimator selfocc --image out/selfocc_test/images/",
        check=lambda r: _estimate(r, "out/selfocc_test.estimate.json", "selfocc", camera_assumed=False,
                                  front_end="parts+selfocc")),
    Cmd(".venv/bin/python -m pipeline evaluate --estimator selfocc --data out/selfocc_test",
        set={"--report": "{tmp}/selfocc_report"},
        add=["--test-frames-per-clip", "1", "--views", "0", "--no-ablation", "--max-samples", "1", "--no-progress"],
        check=_files("{tmp}/selfocc_report/report.md", "{tmp}/selfocc_report/results.csv")),
    Cmd(".venv/bin/python -m pipeline train --estimator selfocc",
        add=["--out", "{tmp}/selfocc_model", "--frames-per-clip", "1", "--components", "1", "--no-progress",
             "--clips", *SELFOCC_TRAIN_CLIPS[:4]],  # a fixed sample: the test must not grow with the data folder
        check=_files("{tmp}/selfocc_model/stage3d.npz", "{tmp}/selfocc_model/stage3d.json")),
    Cmd(".venv/bin/python -m pipeline.selfocc.photos --front-end mediapipe", check=_printed("PCK")),
    Cmd(".venv/bin/python -m pipeline.selfocc.realism --out out/realism --report docs/realism_report.md",
        set={"--out": "{tmp}/out/realism", "--report": "{tmp}/realism_report.md"},
        add=["--renders", "2", "--steps", "2", "--batch-size", "2", "--max-photos", "1", "--arms", "a_plain",
             "b_full", "--no-mediapipe"],
        check=_files("{tmp}/realism_report.md", "{tmp}/realism_report_per_group.png",
                     "{tmp}/out/realism/realism.json")),
    # add-on
    Cmd(".venv/bin/python addon/build.py --out dist/",
        check=lambda r: assert_one_zip(r.path("dist"))),
    # mocap and retargeting
    Cmd(".venv/bin/python -m datagen.mocap info ", check=_printed("frames")),
    Cmd(".venv/bin/python -m datagen.retarget report ", check=_printed("PASS")),
    Cmd(".venv/bin/python -m datagen.retarget sheet ", add=["--frames", "1"],
        check=lambda r: _png(r, "out/retarget_sheet.png")),
    # bodies
    Cmd(".venv/bin/python scripts/bodies_sheet.py", set={"--n": "2"},
        check=lambda r: (_png(r, "out/bodies_tpose.png"), _png(r, "out/bodies_motion.png"))),
]


def assert_one_zip(folder: Path) -> None:
    import zipfile

    zips = list(folder.glob("*.zip"))
    assert len(zips) == 1, zips
    with zipfile.ZipFile(zips[0]) as z:
        assert z.testzip() is None and any(n.endswith("__init__.py") for n in z.namelist())


# --------------------------------------------------------------------------- matching (fast)

COMMANDS = readme_commands()
RUN_COMMANDS = [c for c in COMMANDS if c.text not in EXCLUDED]


def _entry_of(command: object) -> list[Cmd]:
    return [e for e in TABLE if e.matches(command)]


def test_parser_and_rewrites() -> None:
    """Continuations joined, comments and blank lines dropped, other fences ignored; rewrites only resize / move."""
    md = "x\n```bash\n# a comment\n\nprog -m mod --num 100 --out out/a \\\n    --seed 0  # trailing\n```\n" \
         "```toml\nnot = 'a command'\n```\n```bash\nbash scripts/demo.sh\n```\n"
    cmds = parse_commands(md)
    assert [(c.text, c.line) for c in cmds] == [("prog -m mod --num 100 --out out/a --seed 0", 5),
                                                ("bash scripts/demo.sh", 12)]
    tmp = Path("/tmp/t")
    assert Cmd("prog", set={"--num": "1"}, add=["--steps", "{tmp}/s"]).argv(cmds[0], tmp) == [
        "prog", "-m", "mod", "--num", "1", "--out", "/tmp/t/out/a", "--seed", "0", "--steps", "/tmp/t/s"]
    with pytest.raises(AssertionError, match="lacks"):
        Cmd("prog", set={"--steps": "1"}).argv(cmds[0], tmp)
    with pytest.raises(AssertionError, match="has"):
        Cmd("prog", add=["--num", "1"]).argv(cmds[0], tmp)
    assert relocate("../shared/data/mocap/x.bvh", tmp, "/data") == "/data/mocap/x.bvh"
    assert isinstance(cmds[0], ReadmeCommand)


def test_readme_has_the_excluded_commands() -> None:
    texts = {c.text for c in COMMANDS}
    assert set(EXCLUDED) <= texts, f"EXCLUDED names commands the README no longer has: {set(EXCLUDED) - texts}"


def test_every_readme_command_has_one_entry() -> None:
    problems = [f"README.md:{c.line}: {len(_entry_of(c))} table entries match {c.text!r}"
                for c in RUN_COMMANDS if len(_entry_of(c)) != 1]
    assert not problems, "\n".join(problems)


def test_every_entry_matches_one_readme_command() -> None:
    problems = [f"table entry {e.key!r} matches {n} README commands"
                for e in TABLE if (n := sum(e.matches(c) for c in RUN_COMMANDS)) != 1]
    assert not problems, "\n".join(problems)


def test_table_is_in_readme_order() -> None:
    order = [next(i for i, c in enumerate(RUN_COMMANDS) if e.matches(c)) for e in TABLE
             if any(e.matches(c) for c in RUN_COMMANDS)]
    assert order == sorted(order), "keep TABLE in README order (commands read what earlier ones wrote)"


# --------------------------------------------------------------------------- running (slow)

#: Checkout folders the commands write to by default (the table moves those outputs into the tmp root).
PROTECTED = ("models", "docs/fisheye_report", "docs/selfocc_report")


def _snapshot() -> dict[str, tuple[int, int]]:
    """(mtime, size) of the files under PROTECTED and under every checkout path a README command names as output."""
    roots = [REPO_ROOT / rel for rel in PROTECTED]
    for c in COMMANDS:
        for a in c.argv[1:]:
            if relocate(a, Path("/")) != a or ("/" not in a and "." in a.strip(".")):  # out/..., runs/..., x.json
                roots.append(REPO_ROOT / a)
    files = [f for r in roots for f in ([r] if r.is_file() else r.rglob("*") if r.is_dir() else []) if f.is_file()]
    return {str(f.relative_to(REPO_ROOT)): (f.stat().st_mtime_ns, f.stat().st_size) for f in files}


class Runner:
    """Runs the README's commands in README order, each once, as the tests ask for them."""

    def __init__(self, tmp: Path) -> None:
        self.tmp, self.results, self.before = tmp, {}, _snapshot()

    def result(self, index: int) -> Run:
        for i in range(index + 1):
            entries = _entry_of(RUN_COMMANDS[i])
            if i not in self.results and len(entries) == 1:
                self.results[i] = run_command(entries[0], RUN_COMMANDS[i], self.tmp)
        return self.results[index]


@pytest.fixture(scope="module")
def runner(tmp_path_factory: pytest.TempPathFactory) -> Runner:
    return Runner(tmp_path_factory.mktemp("readme"))


def _index(entry: Cmd) -> int:
    found = [i for i, c in enumerate(RUN_COMMANDS) if entry.matches(c)]
    assert len(found) == 1, f"table entry {entry.key!r} matches {len(found)} README commands"
    return found[0]


@pytest.mark.slow
@pytest.mark.parametrize("entry", TABLE, ids=[e.key.replace(".venv/bin/", "")[:70] for e in TABLE])
def test_readme_command(entry: Cmd, runner: Runner) -> None:
    r = runner.result(_index(entry))
    assert r.proc.returncode == 0, (f"{' '.join(r.argv)}\nexit status {r.proc.returncode} after {r.seconds:.0f} s:\n"
                                    f"{r.output[-4000:]}")
    if entry.check is not None:
        entry.check(r)


@pytest.mark.slow
def test_readme_commands_leave_the_checkout_alone(runner: Runner) -> None:
    for i in range(len(RUN_COMMANDS)):
        if len(_entry_of(RUN_COMMANDS[i])) == 1:
            runner.result(i)
    after = _snapshot()
    changed = sorted(k for k in set(after) | set(runner.before) if after.get(k) != runner.before.get(k))
    assert not changed, f"README commands wrote into the checkout: {changed[:20]}"
