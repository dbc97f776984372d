"""Every scene in scenes/ loads, matches what scenes/README.md says about it, and the
benchmark scene is laid out as specified."""

from __future__ import annotations

import re
import shutil

import numpy as np
import pytest

from softocc.scene import load, parse_3ds
from softocc.scene.tds_write import scene_to_3ds
from tests.scene import SCENES

FILES = sorted(p for p in SCENES.iterdir() if p.suffix in (".toml", ".3ds"))


def _readme_rows() -> dict[str, tuple[int, int, int, str]]:
    """{file: (objects, triangles, lights, mode)} from the table in scenes/README.md."""
    rows = {}
    for line in (SCENES / "README.md").read_text().splitlines():
        m = re.match(r"\|\s*`([^`]+)`\s*\|\s*([\d,]+)\s*\|\s*([\d,]+)\s*\|\s*([\d,]+)\s*\|"
                     r"\s*(global|perspective)\s*\|", line)
        if m:
            rows[m.group(1)] = tuple(int(g.replace(",", "")) for g in m.groups()[1:4]) \
                + (m.group(5),)
    return rows


def test_the_expected_scenes_exist():
    names = {p.name for p in FILES}
    assert {"cornell.toml", "spot.toml", "panel.toml", "omni.toml", "boxes.toml",
            "large.toml", "model3ds.toml", "model3ds.3ds"} <= names
    for p in SCENES.rglob("*"):
        if p.is_file():
            assert p.stat().st_size < 200_000, p


@pytest.mark.parametrize("path", FILES, ids=[p.name for p in FILES])
def test_scene_loads_as_documented(path):
    s = load(path)
    rows = _readme_rows()
    assert path.name in rows, f"scenes/README.md does not describe {path.name}"
    assert (len(s.objects), s.triangle_count, len(s.lights), s.mode) == rows[path.name]
    for o in s.objects:
        np.testing.assert_allclose(np.linalg.norm(o.normals, axis=1), 1.0, atol=1e-6)


def test_light_kinds_of_the_demo_scenes():
    kinds = {name: [(lt.kind, lt.two_sided) for lt in load(SCENES / name).lights]
             for name in ("cornell.toml", "spot.toml", "panel.toml", "omni.toml")}
    assert kinds == {"cornell.toml": [("area", False)], "spot.toml": [("spot", False)],
                     "panel.toml": [("area", True)], "omni.toml": [("omni", False)]}
    assert load(SCENES / "spot.toml").lights[0].angle == 60.0


def test_benchmark_scene_layout():
    s = load(SCENES / "boxes.toml")
    assert s.mode == "global"
    floor, *boxes = s.objects
    assert len(floor.triangles) == 2 * 64 * 64 and len(floor.positions) == 65 * 65
    np.testing.assert_array_equal(floor.bounds, [[-5, -5, 0], [5, 5, 0]])
    assert len(boxes) == 10
    for b in boxes:
        h = b.bounds[1, 2] - b.bounds[0, 2]
        assert 0.5 <= h <= 2.0 and b.bounds[0, 2] == pytest.approx(0.0)
        assert (np.abs(b.bounds[:, :2]) <= 5).all()
    (light,) = s.lights
    assert light.area == 4.0
    np.testing.assert_array_equal(light.center, [0, 0, 6])
    np.testing.assert_array_equal(light.normal, [0, 0, -1])


def test_large_scene_is_large():
    s = load(SCENES / "large.toml")
    assert s.triangle_count >= 200_000


def test_model3ds_is_the_export_of_its_source(tmp_path):
    src = load(SCENES / "model3ds.toml")
    model = load(SCENES / "model3ds.3ds")
    assert [o.name for o in model.objects] == [o.name for o in src.objects]
    for a, b in zip(src.objects, model.objects, strict=True):
        np.testing.assert_allclose(b.positions[b.triangles], a.positions[a.triangles],
                                   atol=1e-6)
        if a.uvs is not None:
            np.testing.assert_allclose(b.uvs[b.triangles], a.uvs[a.triangles], atol=1e-6)
            np.testing.assert_array_equal(b.material.texture, a.material.texture)
    floor = model.objects[0]
    assert floor.material.texture_file.name == "checker.png"
    (light,) = model.lights
    assert light.name == "panel" and light.area == pytest.approx(src.lights[0].area)
    assert model.camera is not None
    # The committed file is what the exporter writes today (up to float rounding).
    copy = tmp_path / "scenes"
    shutil.copytree(SCENES, copy)
    fresh = scene_to_3ds(load(copy / "model3ds.toml"), copy / "fresh.3ds")
    a, b = parse_3ds(fresh.read_bytes()), parse_3ds((SCENES / "model3ds.3ds").read_bytes())
    assert a.materials == b.materials
    assert [m.name for m in a.meshes] == [m.name for m in b.meshes]
    for ma, mb in zip(a.meshes, b.meshes, strict=True):
        np.testing.assert_allclose(ma.vertices, mb.vertices, atol=1e-6)
        np.testing.assert_array_equal(ma.faces, mb.faces)
        np.testing.assert_array_equal(ma.smoothing, mb.smoothing)
    assert len(a.cameras) == len(b.cameras) == 1
