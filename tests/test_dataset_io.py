"""Dataset on disk: atomic sample writes, reading and verification, COCO export, contact sheet, PoseDataset."""

from __future__ import annotations

import errno
import json
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import OpenEXR
import pytest
import torch

from datagen.cli import coco as coco_cli
from datagen.cli import contact_sheet as contact_sheet_cli
from datagen.core import cameras
from datagen.core.paths import REPO_ROOT
from datagen.dataset import coco, contact_sheet, writer
from datagen.dataset.layout import MANIFEST_FIELDS, DatasetError, remove_temp_files, sample_files, temp_files
from datagen.dataset.reader import (
    existing_ids,
    iter_labels,
    read_depth,
    read_image,
    read_label,
    read_manifest,
    read_mask,
    verify_dataset,
)
from datagen.dataset.writer import (
    atomic_write,
    check_disk_space,
    current_code_version,
    estimate_sample_bytes,
    make_manifest,
    write_manifest,
    write_sample,
)
from datagen.mocap import canonical_joints
from pipeline.common.dataset import PoseDataset, split_by_clip
from tests.fixtures_dataset import CLIPS, make_synthetic_dataset, tiny_sample

N = 6
CHECKER = REPO_ROOT.parent / "shared" / "tools" / "check_dataset.py"
SKELETONS = REPO_ROOT / "datagen" / "mocap" / "skeletons"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The synthetic dataset, shared read-only by the tests of this module."""
    return make_synthetic_dataset(tmp_path_factory.mktemp("ds") / "out", n=N)


@pytest.fixture
def copy(dataset: Path, tmp_path: Path) -> Path:
    """A private copy of the dataset for tests that damage it."""
    return Path(shutil.copytree(dataset, tmp_path / "copy"))


def _labels(root: Path) -> list[dict[str, Any]]:
    return list(iter_labels(root))


def _sample_files_on_disk(root: Path, sid: str) -> list[Path]:
    return sorted(p for p in root.rglob(f"*{sid}*") if p.is_file())


# --------------------------------------------------------------------------- the written dataset


@pytest.mark.skipif(not CHECKER.is_file(), reason=f"independent checker {CHECKER} not present")
def test_shared_checker_passes(dataset: Path) -> None:
    python = REPO_ROOT / ".venv" / "bin" / "python"
    exe = str(python) if python.is_file() else sys.executable
    run = subprocess.run([exe, str(CHECKER), str(dataset)], capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == 0, run.stdout + run.stderr
    assert run.stdout.strip().endswith("OK")


def test_layout_manifest_and_own_verification(dataset: Path) -> None:
    assert verify_dataset(dataset) == []
    ids = [f"{i:08d}" for i in range(N)]
    assert existing_ids(dataset) == ids
    for sub, ext in (("images", ".png"), ("depth", ".exr"), ("masks", ".png"), ("labels", ".json")):
        names = sorted(p.name for p in (dataset / sub).iterdir() if not p.name.endswith("_ray.exr"))
        assert names == [i + ext for i in ids]
    m = read_manifest(dataset)
    assert set(MANIFEST_FIELDS) <= set(m)
    assert m["format"] == "posesynth-dataset" and m["num_samples"] == N and m["joint_names"] == canonical_joints()
    assert m["camera_models"] == ["kannala_brandt", "pinhole"]
    labels = _labels(dataset)
    assert [lab["id"] for lab in labels] == ids
    assert {lab["camera"]["rig"] for lab in labels} == {"external", "egocentric"}
    assert all(lab["image"] == sample_files(lab["id"])["image"] for lab in labels)


def test_files_hold_what_the_contract_says(dataset: Path) -> None:
    for lab in _labels(dataset):
        img = cv2.imread(str(dataset / lab["image"]), cv2.IMREAD_UNCHANGED)
        assert img.dtype == np.uint8 and img.shape == (lab["height"], lab["width"], 3)
        fisheye = lab["camera"]["model"] != "pinhole"
        with OpenEXR.File(str(dataset / lab["depth"]), separate_channels=True) as exr:  # an independent reader
            channels = exr.channels()
            assert sorted(channels) == [lab["depth_channel"]] == ["Y"]
            assert channels["Y"].pixels.dtype == np.float32
        assert ("depth_ray" in lab) == fisheye
        z = read_depth(dataset / lab["depth"])
        mask = read_mask(dataset / lab["mask"])
        assert z.shape == mask.shape == (lab["height"], lab["width"])
        assert ((z != 0) == (mask > 0)).all()  # depth 0 exactly where there is no surface
        if fisheye:
            ray = read_depth(dataset / lab["depth_ray"])
            on = mask > 0
            assert (np.abs(ray[on]) >= np.abs(z[on]) - 1e-5).all()  # a ray is never shorter than its z
        ys, xs = np.nonzero(mask)
        assert lab["bbox"] == [xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1]


def test_write_sample_round_trip(tmp_path: Path) -> None:
    rgb, depth, mask, label = tiny_sample("00000007")
    ray = depth * 1.01
    paths = write_sample(tmp_path, "00000007", rgb, depth, mask, label, ray_distance=ray)
    assert set(paths) == {"image", "depth", "mask", "label"}
    bgr = cv2.imread(str(paths["image"]))
    assert tuple(bgr[10, 12]) == (0, 0, 255)  # RGB red is stored as a red PNG
    assert (read_image(paths["image"]) == rgb).all()
    assert (read_depth(paths["depth"]) == depth).all() and read_depth(paths["depth"]).dtype == np.float32
    assert np.allclose(read_depth(tmp_path / "depth" / "00000007_ray.exr"), ray)
    assert (read_mask(paths["mask"]) == mask).all()
    assert read_label(paths["label"]) == {**json.loads(json.dumps(label)), "depth_channel": "Y",
                                          "depth_ray": "depth/00000007_ray.exr"}
    with pytest.raises(DatasetError, match=r"cannot read the depth EXR"):
        read_depth(paths["image"])
    assert existing_ids(tmp_path) == ["00000007"] and temp_files(tmp_path) == []


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"id": "00000008"}, "field 'id'"),
        ({"image": "images/other.png"}, "field 'image'"),
        ({"width": 33}, "field 'width'"),
        ({"seed": float("nan")}, "Out of range float"),
    ],
)
def test_invalid_sample_is_refused_before_any_file(tmp_path: Path, change: dict[str, Any], message: str) -> None:
    rgb, depth, mask, label = tiny_sample("00000007")
    with pytest.raises(ValueError, match=message):
        write_sample(tmp_path, "00000007", rgb, depth, mask, {**label, **change})
    assert not any(p.is_file() for p in tmp_path.rglob("*"))


def test_invalid_arrays_are_refused(tmp_path: Path) -> None:
    rgb, depth, mask, label = tiny_sample("00000007")
    with pytest.raises(ValueError, match=r"rgb must be a \(H, W, 3\) uint8"):
        write_sample(tmp_path, "00000007", rgb.astype(np.float32), depth, mask, label)
    bad = depth.copy()
    bad[0, 0] = np.inf
    with pytest.raises(ValueError, match="NaN or infinite"):
        write_sample(tmp_path, "00000007", rgb, bad, mask, label)
    with pytest.raises(ValueError, match="sample id"):
        write_sample(tmp_path, "../evil", rgb, depth, mask, label)


# --------------------------------------------------------------------------- atomicity and resume


def _half_written_exr(path: Path, channels: Any, attributes: Any = None) -> None:
    path.write_bytes(b"\x76\x2f\x31\x01 partial exr")
    raise OSError(errno.ENOSPC, "No space left on device")


def test_failed_depth_write_leaves_no_label_and_no_files(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    rgb, depth, mask, label = tiny_sample("00000001")
    write_sample(tmp_path, "00000001", rgb, depth, mask, label)  # a finished neighbour stays intact
    rgb, depth, mask, label = tiny_sample("00000002")
    monkeypatch.setattr(writer, "_write_exr", _half_written_exr)
    with pytest.raises(OSError, match="No space left"):
        write_sample(tmp_path, "00000002", rgb, depth, mask, label)
    assert _sample_files_on_disk(tmp_path, "00000002") == []  # no label, no image (written before), no temp
    assert temp_files(tmp_path) == []
    assert existing_ids(tmp_path) == ["00000001"]
    assert len(_sample_files_on_disk(tmp_path, "00000001")) == 4


def test_failed_mask_write_over_a_finished_sample_undoes_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    rgb, depth, mask, label = tiny_sample("00000003")
    write_sample(tmp_path, "00000003", rgb, depth, mask, label)
    real = cv2.imwrite

    def failing_imwrite(name: str, img: np.ndarray, params: Any = None) -> bool:
        if f"{Path('masks')}" in name:
            Path(name).write_bytes(b"\x89PNG partial")
            raise cv2.error("simulated encoder failure")
        return real(name, img, params if params is not None else [])

    monkeypatch.setattr(writer.cv2, "imwrite", failing_imwrite)
    with pytest.raises(cv2.error, match="simulated"):
        write_sample(tmp_path, "00000003", rgb, depth, mask, label)  # re-render over a finished sample
    assert _sample_files_on_disk(tmp_path, "00000003") == []
    assert existing_ids(tmp_path) == [] and verify_dataset(tmp_path, check_files=False) == [
        f"{tmp_path / 'manifest.json'}: manifest not found"]


def test_label_is_written_last(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    order: list[str] = []
    real = atomic_write

    def recording(path: Path, write: Any) -> Path:
        order.append(Path(path).parent.name)
        return real(path, write)

    monkeypatch.setattr(writer, "atomic_write", recording)
    monkeypatch.setattr(writer, "atomic_write_json", lambda path, obj: recording(
        path, lambda tmp: tmp.write_text(json.dumps(obj))))
    rgb, depth, mask, label = tiny_sample("00000001")
    write_sample(tmp_path, "00000001", rgb, depth, mask, label)
    assert order == ["images", "depth", "masks", "labels"]


_KILL_SCRIPT = """
import os, signal, sys
sys.path.insert(0, sys.argv[2])
from datagen.dataset import writer
from tests.fixtures_dataset import tiny_sample

def die(path, channels, attributes=None):
    path.write_bytes(b"half an EXR")
    os.kill(os.getpid(), signal.SIGKILL)

writer._write_exr = die
rgb, depth, mask, label = tiny_sample("00000009")
writer.write_sample(sys.argv[1], "00000009", rgb, depth, mask, label)
"""


def test_sigkill_mid_sample_then_resume(tmp_path: Path) -> None:
    run = subprocess.run([sys.executable, "-c", _KILL_SCRIPT, str(tmp_path), str(REPO_ROOT)], capture_output=True,
                         text=True, timeout=120, check=False)
    assert run.returncode == -9, run.stderr
    assert (tmp_path / "images" / "00000009.png").is_file()  # the image landed before the kill
    assert not (tmp_path / "labels").exists() and existing_ids(tmp_path) == []  # ... but the sample is not done
    assert [p.parent.name for p in temp_files(tmp_path)] == ["depth"]
    assert any("stray temporary file" in p for p in verify_dataset(tmp_path, check_files=False))
    remove_temp_files(tmp_path)
    rgb, depth, mask, label = tiny_sample("00000009")
    write_sample(tmp_path, "00000009", rgb, depth, mask, label)  # resume redoes the sample
    assert existing_ids(tmp_path) == ["00000009"] and temp_files(tmp_path) == []
    assert len(_sample_files_on_disk(tmp_path, "00000009")) == 4


def test_killed_run_leftovers_are_reported_and_cleared(copy: Path) -> None:
    (copy / "labels" / "00000004.json").unlink()  # killed after the mask, before the label
    stray = copy / "depth" / ".00000005.abcd1234.tmp.exr"
    stray.write_bytes(b"half")
    (copy / "labels" / ".00000005.x1y2.tmp.json").write_text('{"id": ')
    assert "00000004" not in existing_ids(copy) and len(existing_ids(copy)) == N - 1
    problems = verify_dataset(copy)
    assert any("stray temporary file" in p and str(stray) in p for p in problems)
    assert any("00000004.png: sample file without a label" in p for p in problems)
    assert any("5 labels, the manifest's num_samples is 6" in p for p in problems)
    removed = remove_temp_files(copy)
    assert len(removed) == 2 and temp_files(copy) == []


# --------------------------------------------------------------------------- errors name the file and field


def test_corrupt_label_names_the_file(copy: Path) -> None:
    path = copy / "labels" / "00000002.json"
    path.write_text(path.read_text()[:200])  # truncated
    with pytest.raises(DatasetError, match=r"00000002\.json: the label is not valid JSON") as info:
        read_label(path)
    assert info.value.path == path
    with pytest.raises(DatasetError, match=r"00000002\.json"):
        list(iter_labels(copy))
    assert any("00000002.json" in p and "not valid JSON" in p for p in verify_dataset(copy))
    with pytest.raises(DatasetError, match=r"00000002\.json"):
        PoseDataset(copy, load_images=False)[2]
    assert "00000002" in existing_ids(copy)  # a label file exists: done, unless asked for valid labels only
    assert existing_ids(copy, valid_only=True) == [f"{i:08d}" for i in range(N) if i != 2]


def test_label_missing_field_names_the_field(copy: Path) -> None:
    path = copy / "labels" / "00000001.json"
    label = json.loads(path.read_text())
    del label["camera"]["fx"]
    label["visibility"] = label["visibility"][:-1]
    path.write_text(json.dumps(label))
    with pytest.raises(DatasetError, match=r"00000001\.json: field 'camera\.fx': missing") as info:
        read_label(path)
    assert info.value.field == "camera.fx"
    label["camera"]["fx"] = 10.0
    path.write_text(json.dumps(label))
    with pytest.raises(DatasetError, match=r"field 'visibility': has shape \(26,\), expected \(27,\)"):
        read_label(path)


def test_manifest_errors(copy: Path, tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match=r"manifest\.json: manifest not found"):
        read_manifest(tmp_path / "nothing")
    m = json.loads((copy / "manifest.json").read_text())
    (copy / "manifest.json").write_text(json.dumps({**m, "format": "other"}))
    with pytest.raises(DatasetError, match=r"manifest\.json: field 'format': is 'other'"):
        read_manifest(copy)
    with pytest.raises(DatasetError, match="field 'format'"):
        PoseDataset(copy)
    del m["part_names"]
    with pytest.raises(DatasetError, match="field 'part_names': missing"):
        write_manifest(copy, m)
    full = make_manifest(config={}, seed=1, num_samples=0, joint_names=["a"], camera_models=["pinhole", "pinhole"],
                         part_names=[], blender_version="4.2.0", code_version="x")
    assert full["camera_models"] == ["pinhole"] and full["created"].endswith("+00:00")
    assert current_code_version().startswith("0.")


def test_check_disk_space(tmp_path: Path) -> None:
    assert check_disk_space(tmp_path / "not" / "yet", 1) > 0
    with pytest.raises(OSError, match=f"not enough disk space for the dataset in {tmp_path}") as info:
        check_disk_space(tmp_path, 10**18)
    assert info.value.errno == errno.ENOSPC
    assert estimate_sample_bytes(256, 256, ray_distance=True) > 256 * 256 * 12


# --------------------------------------------------------------------------- COCO export


@pytest.mark.parametrize("joint_set", ["coco17", "canonical"])
def test_coco_export_loads_in_pycocotools(dataset: Path, tmp_path: Path, joint_set: str) -> None:
    from pycocotools.coco import COCO

    dest = coco.export_coco(dataset, tmp_path / "coco.json", joint_set=joint_set)
    api = COCO(str(dest))
    names, sources, _ = coco.joint_set_spec(joint_set)
    cat = api.loadCats(api.getCatIds(catNms=["person"]))[0]
    assert cat["keypoints"] == names and len(names) == (17 if joint_set == "coco17" else 27)
    assert all(1 <= a <= len(names) and 1 <= b <= len(names) for a, b in cat["skeleton"])
    assert sorted(api.getImgIds()) == list(range(N))
    for lab in _labels(dataset):
        img = api.loadImgs([int(lab["id"])])[0]
        assert (img["file_name"], img["width"], img["height"]) == (lab["image"], lab["width"], lab["height"])
        anns = api.loadAnns(api.getAnnIds(imgIds=[int(lab["id"])]))
        assert len(anns) == 1
        ann = anns[0]
        kp = np.asarray(ann["keypoints"], dtype=np.float64).reshape(-1, 3)
        idx = {n: i for i, n in enumerate(lab["joint_names"])}
        for k, src in enumerate(sources):
            if src is None:  # COCO face keypoints: no canonical counterpart
                assert kp[k].tolist() == [0, 0, 0]
                continue
            j = idx[src]
            assert kp[k, 2] == lab["visibility"][j]
            if kp[k, 2] > 0:  # COCO pixel centres are at +0.5 of OpenCV's
                assert np.allclose(kp[k, :2], np.asarray(lab["joints_2d"][j]) + 0.5, atol=1e-9)
            else:
                assert kp[k, :2].tolist() == [0, 0]
        assert ann["num_keypoints"] == int((kp[:, 2] > 0).sum()) > 0
        person = read_mask(dataset / lab["mask"]) > 0
        assert ann["bbox"] == lab["bbox"] and ann["area"] == person.sum() and ann["iscrowd"] == 0
        assert (api.annToMask(ann) == person).all()


def test_coco_mapping_and_cli(dataset: Path, tmp_path: Path) -> None:
    mapped = {k: v for k, v in coco.COCO17_FROM_CANONICAL.items() if v is not None}
    assert len(mapped) == 12 and set(mapped.values()) <= set(canonical_joints())
    assert set(coco.COCO17_FROM_CANONICAL) == set(coco.COCO17_NAMES)
    out = tmp_path / "c.json"
    assert coco_cli.main([str(dataset), "--out", str(out), "--joints", "canonical", "--no-segmentation"]) == 0
    data = json.loads(out.read_text())
    assert "segmentation" not in data["annotations"][0]
    assert coco_cli.main([str(tmp_path / "missing"), "--out", str(out)]) == 1
    with pytest.raises(ValueError, match="joint_set='coco18'"):
        coco.joint_set_spec("coco18")


def test_rle_matches_pycocotools() -> None:
    from pycocotools import mask as mask_utils

    rng = np.random.default_rng(0)
    for first in (False, True):
        m = rng.random((7, 5)) > 0.5
        m[0, 0] = first
        rle = coco.rle_encode(m)
        decoded = mask_utils.decode(mask_utils.frPyObjects(rle, *rle["size"]))
        assert (decoded.astype(bool) == m).all()


# --------------------------------------------------------------------------- contact sheet


def test_contact_sheet_size_and_content(dataset: Path, tmp_path: Path) -> None:
    dest = contact_sheet.contact_sheet(dataset, tmp_path / "sheet.png", n=16, cols=4)
    sheet = cv2.imread(str(dest))
    cap = contact_sheet.caption_height(128)
    assert sheet.shape == (2 * (128 + cap), 4 * 128, 3)  # 6 samples: 2 rows of 4
    colours = {tuple(int(c) for c in px) for px in sheet.reshape(-1, 3)}
    assert contact_sheet._VISIBLE_BGR in colours and contact_sheet._OCCLUDED_BGR in colours
    assert contact_sheet._OUTLINE_BGR in colours
    assert contact_sheet_cli.main([str(dataset), "--out", str(tmp_path / "s2.png"), "--n", "3", "--tile", "200"]) == 0
    assert cv2.imread(str(tmp_path / "s2.png")).shape == (200 + contact_sheet.caption_height(200), 3 * 200, 3)
    lines = contact_sheet.caption(read_label(dataset / "labels" / "00000001.json"))
    assert lines[0] == "00000001 kannala_brandt external" and lines[1].startswith("k1=")
    assert lines[2].startswith(Path(CLIPS[1]).name + " frame ")
    assert contact_sheet.select_ids([str(i) for i in range(10)], 3) == ["0", "4", "9"]


# --------------------------------------------------------------------------- PoseDataset


def _target_from(name: str) -> list[str]:
    return [j["from"] for j in json.loads((SKELETONS / f"{name}.json").read_text())["joints"]]


@pytest.mark.parametrize("joint_set", ["canonical", "xr_egopose16", "humaneva15"])
def test_pose_dataset_shapes_and_values(dataset: Path, joint_set: str) -> None:
    ds = PoseDataset(dataset, joint_set=joint_set)
    assert len(ds) == N
    sources = canonical_joints() if joint_set == "canonical" else _target_from(joint_set)
    J = len(sources)
    assert len(ds.joint_names) == len(ds.parents) == J
    for i, lab in enumerate(_labels(dataset)):
        s = ds[i]
        assert s["id"] == lab["id"]
        assert s["image"].shape == (3, lab["height"], lab["width"]) and s["image"].dtype == torch.float32
        assert 0.0 <= float(s["image"].min()) and float(s["image"].max()) <= 1.0
        rgb = read_image(dataset / lab["image"])
        assert torch.allclose(s["image"], torch.from_numpy(rgb).permute(2, 0, 1).float() / 255)
        idx = [lab["joint_names"].index(n) for n in sources]
        assert s["joints_2d"].shape == (J, 2) and s["joints_3d_cam"].shape == (J, 3) and s["visibility"].shape == (J,)
        assert np.allclose(s["joints_2d"].numpy(), np.asarray(lab["joints_2d"])[idx], atol=1e-4)
        assert np.allclose(s["joints_3d_cam"].numpy(), np.asarray(lab["joints_3d_cam"])[idx], atol=1e-6)
        assert s["visibility"].tolist() == [lab["visibility"][j] for j in idx]
        cam = lab["camera"]
        k = [*cam.get("k", []), 0.0, 0.0, 0.0, 0.0][:4]
        assert np.allclose(s["intrinsics"].numpy(), [cam["fx"], cam["fy"], cam["cx"], cam["cy"], *k])
        assert s["camera_model"] == cam["model"] and s["image_size"].tolist() == [lab["width"], lab["height"]]
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=4)))
    assert batch["joints_3d_cam"].shape == (4, J, 3) and batch["image"].shape == (4, 3, 128, 128)
    assert batch["id"] == [f"{i:08d}" for i in range(4)]


def test_pose_dataset_options_and_mean_targets(dataset: Path, tmp_path: Path) -> None:
    ds = PoseDataset(dataset, load_images=False, load_depth=True, load_mask=True,
                     transform=lambda s: {**s, "flag": True})
    s = ds[1]
    assert "image" not in s and s["flag"] and s["depth"].shape == (1, 128, 128) and s["mask"].shape == (128, 128)
    target = tmp_path / "mid.json"
    target.write_text(json.dumps({"kind": "target", "name": "mid", "joints": [
        {"name": "mid_hip", "from": {"mean": ["l_hip", "r_hip"]}, "parent": None},
        {"name": "head", "from": "head", "parent": "mid_hip"}]}))
    ds = PoseDataset(dataset, joint_set=str(target), load_images=False)
    assert ds.joint_names == ["mid_hip", "head"] and ds.parents == [-1, 0]
    for i, lab in enumerate(_labels(dataset)):
        s = ds[i]
        names = lab["joint_names"]
        P = np.asarray(lab["joints_3d_cam"])
        mid = (P[names.index("l_hip")] + P[names.index("r_hip")]) / 2
        assert np.allclose(s["joints_3d_cam"][0].numpy(), mid, atol=1e-6)
        expected = cameras.from_dict(lab["camera"]).project(mid[None])[0]  # projected, not the mean of 2D points
        assert np.allclose(s["joints_2d"][0].numpy(), expected, atol=1e-3)
        assert int(s["visibility"][0]) in (1, 2)
    with pytest.raises(ValueError, match="joint_set='no_such_set'"):
        PoseDataset(dataset, joint_set="no_such_set")


def test_unreadable_image_names_the_file(copy: Path) -> None:
    image = copy / "images" / "00000003.png"
    image.write_bytes(b"not a png")
    with pytest.raises(DatasetError, match=r"00000003\.png: cannot read the image"):
        PoseDataset(copy)[3]
    image.unlink()
    with pytest.raises(DatasetError, match=r"00000003\.png: image file not found"):
        PoseDataset(copy)[3]


def test_split_by_clip(dataset: Path) -> None:
    ds = PoseDataset(dataset, load_images=False)
    train, test = split_by_clip(ds, ["07_01"])
    assert sorted([*train.indices, *test.indices]) == list(range(N))
    assert set(train.indices).isdisjoint(test.indices)
    assert {Path(ds[i]["clip"]).stem for i in test.indices} == {"07_01"}
    assert {Path(ds[i]["clip"]).stem for i in train.indices} == {"02_01"}
    _, by_name = split_by_clip(ds, ["07_01.bvh"])
    _, by_source = split_by_clip(ds, [CLIPS[1]])
    assert by_name.indices == by_source.indices == test.indices
    with pytest.raises(ValueError, match=r"no sample .* clip\(s\) \['99_99'\].*02_01, 07_01"):
        split_by_clip(ds, ["99_99"])


def test_a_full_disk_leaves_no_partial_sample(tmp_path: Path) -> None:
    """A real ENOSPC: a 256 KiB tmpfs fills up mid-dataset; the sample being written leaves nothing
    behind, every sample with a label is complete, and a resume knows exactly what is missing."""
    import errno
    import os
    import subprocess

    mnt = tmp_path / "small"
    mnt.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)],
                                           capture_output=True, check=False).returncode != 0:
        pytest.skip("mounting a small tmpfs needs root (CI and the dev machines run as root)")
    try:
        rng = np.random.default_rng(0)
        written, failure = 0, None
        for i in range(200):
            sid = f"{i:08d}"
            rgb, depth, mask, label = tiny_sample(sid, 64, 48)
            rgb = rng.integers(0, 256, rgb.shape, dtype=np.uint8)  # noise: PNG cannot compress it
            try:
                write_sample(mnt, sid, rgb, depth, mask, label)
                written += 1
            except OSError as exc:
                failure = (sid, exc)
                break
        assert failure is not None and failure[1].errno == errno.ENOSPC, "the disk never filled"
        assert written >= 1
        sid = failure[0]
        assert not (mnt / "labels" / f"{sid}.json").exists()
        assert all(not (mnt / sub / f"{sid}{ext}").exists()
                   for sub, ext in (("images", ".png"), ("depth", ".exr"), ("masks", ".png")))
        assert temp_files(mnt) == []
        assert existing_ids(mnt) == [f"{i:08d}" for i in range(written)]
        for done in existing_ids(mnt):  # every labelled sample is whole
            assert read_image(mnt / "images" / f"{done}.png").shape == (48, 64, 3)
            assert read_depth(mnt / "depth" / f"{done}.exr").shape == (48, 64)
    finally:
        subprocess.run(["umount", str(mnt)], check=False)
