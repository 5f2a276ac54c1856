"""MakeHuman skins: the shared .mhmat files are read (a fixed sample), bad ones are refused naming the
file and the field, and a MakeHuman sample is rendered with one of them, recorded in its label."""

from __future__ import annotations

from pathlib import Path

import pytest

from datagen.bodies.assets import BodyAssetError
from datagen.bodies.skins import list_skins, read_mhmat
from datagen.core.paths import data_dir
from tests.generate_checks import small_config


def test_shared_skins_are_read() -> None:
    skin = read_mhmat(data_dir() / "bodies/makehuman/skins/young_asian_male/young_asian_male.mhmat")
    assert skin.name == "young_asian_male"
    assert skin.diffuse_texture.name == "young_lightskinned_male_diffuse3.png" and skin.diffuse_texture.is_file()
    assert skin.diffuse_color == (1.0, 0.95, 0.85)
    assert {"young", "asian", "male"} <= set(skin.tags)
    names = [s.name for s in list_skins()]
    assert {"young_asian_male", "old_african_female"} <= set(names) and names == sorted(names)


def test_bad_skins_name_the_file_and_field(tmp_path: Path) -> None:
    bad = tmp_path / "s" / "s.mhmat"
    bad.parent.mkdir()
    bad.write_text("name s\ndiffuseColor 1 1\n")
    with pytest.raises(BodyAssetError, match=r"s\.mhmat: no 'diffuseTexture'"):
        read_mhmat(bad)
    bad.write_text("name s\ndiffuseTexture ../nothing.png\n")
    with pytest.raises(BodyAssetError, match=r"s\.mhmat: diffuseTexture '\.\./nothing\.png' not found"):
        read_mhmat(bad)
    (tmp_path / "t.png").write_bytes(b"x")
    bad.write_text("diffuseTexture ../t.png\ndiffuseColor 1 a 1\n")
    with pytest.raises(BodyAssetError, match="diffuseColor '1 a 1' is not three numbers"):
        read_mhmat(bad)


@pytest.mark.bpy
def test_a_makehuman_sample_wears_a_shared_skin(tmp_path: Path) -> None:
    pytest.importorskip("bpy")
    from datagen.blender.scene import SampleStage
    from datagen.dataset.config import load_config
    from datagen.dataset.sampling import plan_sample, resolve_clips

    cfg = load_config(small_config(tmp_path, "external_pinhole"))
    cfg["body"]["kinds"] = ["makehuman", "mannequin"]
    clips = resolve_clips(cfg)
    plans = [plan_sample(cfg, clips, 3, i) for i in range(8)]
    stage = SampleStage()
    seen = {}
    for plan in plans:
        sample = stage.build(plan)
        seen.setdefault(plan["body"]["kind"], []).append(sample.appearance["skin"])
        if plan["body"]["kind"] == "makehuman":
            images = {n.image.filepath for m in sample.meshes if "posesynth_clothes" not in m  # the skin, not clothes
                      for s in m.material_slots if s.material
                      for n in s.material.node_tree.nodes if n.type == "TEX_IMAGE" and n.image}
            skin = next(s for s in list_skins() if s.name == sample.appearance["skin"])
            assert images == {str(skin.diffuse_texture)}
    assert seen["mannequin"] and all(s is None for s in seen["mannequin"])
    assert len(set(seen["makehuman"])) >= 2  # the skin varies with the appearance seed
