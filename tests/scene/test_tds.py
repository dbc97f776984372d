"""The .3ds reader: round trips through the exporter, a hand-built file, smoothing-group
normals, and corrupt files (always a SceneError naming the chunk, never a crash or hang)."""

from __future__ import annotations

import math
import re
import struct
import time
from pathlib import Path

import numpy as np
import pytest
import skimage.io
from hypothesis import given
from hypothesis import strategies as st

from softocc.scene import Scene, SceneError, load, load_model_scene, parse_3ds, read_3ds
from softocc.scene import tds_write as ex
from softocc.scene.model_scene import model_scene
from softocc.scene.tds import mesh_objects, smoothing_normals


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def _roof():
    """Two faces meeting at a ridge (x = 0), and a far face: 7 vertices, 3 faces."""
    v = np.array([[-1, 0, 0], [0, 0, 1], [0, 1, 1.25], [-1, 1, 0], [1, 0, 0], [1, 1, 0],
                  [5, 5, 5]], dtype=np.float64)
    f = np.array([[0, 1, 2], [1, 4, 5], [2, 1, 5]])
    return v, f


def _sample_file(tmp: Path, texture: bool = True) -> bytes:
    """``_sample_bytes(texture)``, with its texture file written to ``tmp``."""
    if texture:
        skimage.io.imsave(tmp / "tex.png", np.full((4, 4, 3), 200, np.uint8),
                          check_contrast=False)
    return _sample_bytes(texture)


def _sample_bytes(texture: bool = True) -> bytes:
    """A small file: a floor textured with tex.png, a roof, an emissive lamp, a camera."""
    floor_v = np.array([[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]], dtype=np.float64)
    floor_uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=np.float64)
    lamp_v = floor_v * 0.25 + [0, 0, 3]
    roof_v, roof_f = _roof()
    mats = [ex.ExportMaterial("wood", (0.5, 0.4, 0.3), (0.2, 0.2, 0.2), shininess=50,
                              texture="tex.png" if texture else None),
            ex.ExportMaterial("glow", (1.0, 0.5, 0.25), self_illum=80, color_chunk="byte",
                              percent_chunk="float"),
            ex.ExportMaterial("red", (1.0, 0.0, 0.0), two_sided=True)]
    meshes = [
        ex.ExportMesh("floor", floor_v, [[0, 1, 2], [0, 2, 3]], floor_uv, [1, 1],
                      [("wood", [0, 1])]),
        ex.ExportMesh("roof", roof_v, roof_f, None, [1, 1, 2], [("red", [0, 1, 2])]),
        ex.ExportMesh("lamp", lamp_v, [[0, 2, 1], [0, 3, 2]], None, [1, 1],
                      [("glow", [0, 1])]),
    ]
    cams = [ex.ExportCamera("cam", (0, -6, 2), (0, 0, 0.5), roll=0.0, lens=35.0,
                            near=0.1, far=50.0)]
    return ex.build_3ds(meshes, mats, cams)


def test_round_trip_raw(tmp_path):
    data = _sample_file(tmp_path)
    t = parse_3ds(data, tmp_path / "x.3ds")
    assert t.version == 3 and t.master_scale == 1.0
    assert list(t.materials) == ["wood", "glow", "red"]
    wood, glow, red = (t.materials[k] for k in ("wood", "glow", "red"))
    np.testing.assert_allclose(wood.diffuse, [0.5, 0.4, 0.3], atol=1e-7)
    np.testing.assert_allclose(wood.specular, [0.2, 0.2, 0.2], atol=1e-7)
    assert wood.shininess == 50 and wood.texture == "tex.png" and not wood.two_sided
    np.testing.assert_allclose(glow.diffuse, [1.0, 128 / 255, 64 / 255])  # byte colors
    assert glow.self_illum == pytest.approx(80)
    assert red.two_sided
    assert [m.name for m in t.meshes] == ["floor", "roof", "lamp"]
    roof_v, roof_f = _roof()
    roof = t.meshes[1]
    np.testing.assert_array_equal(roof.vertices, roof_v.astype(np.float32))
    np.testing.assert_array_equal(roof.faces, roof_f)
    np.testing.assert_array_equal(roof.smoothing, [1, 1, 2])
    assert roof.uvs is None and [g[0] for g in roof.groups] == ["red"]
    np.testing.assert_array_equal(t.meshes[0].uvs, [[0, 0], [1, 0], [1, 1], [0, 1]])
    np.testing.assert_array_equal(t.meshes[0].matrix, np.eye(4, 3))
    (cam,) = t.cameras
    np.testing.assert_array_equal(cam.position, [0, -6, 2])
    assert cam.lens == 35.0 and cam.near == pytest.approx(0.1) and cam.far == 50.0


def test_round_trip_scene(tmp_path):
    f = tmp_path / "model.3ds"
    f.write_bytes(_sample_file(tmp_path))
    s = load_model_scene(f, camera_size=(400, 300))
    assert [o.name for o in s.objects] == ["floor", "roof"]
    (lamp,) = s.lights
    assert lamp.name == "lamp" and lamp.kind == "area" and lamp.area == pytest.approx(1.0)
    np.testing.assert_allclose(lamp.normal, [0, 0, -1])
    # emission = 0.8 x diffuse (1, 128/255, 64/255): intensity 0.8, color the diffuse.
    assert lamp.intensity == pytest.approx(0.8)
    np.testing.assert_allclose(lamp.color, [1.0, 128 / 255, 64 / 255], rtol=1e-6)
    floor, roof = s.objects
    assert floor.material.texture.shape == (4, 4, 3)
    assert floor.material.texture_file == tmp_path / "tex.png"
    assert floor.material.shininess == pytest.approx(64.0)  # 50 % x 1.28
    np.testing.assert_array_equal(floor.uvs, [[0, 0], [1, 0], [1, 1], [0, 1]])
    assert roof.two_sided and floor.material.name == "wood"
    # Camera: 35 mm lens on 36 mm film, 4:3 aspect.
    fov_x = 2 * math.atan(18 / 35)
    assert s.camera.fov_y == pytest.approx(math.degrees(2 * math.atan(math.tan(fov_x / 2)
                                                                      * 0.75)))
    assert s.camera.size == (400, 300) and s.camera.near == pytest.approx(0.1)
    assert s.mode == "perspective"
    assert load_model_scene(f, use_camera=False).mode == "global"


def test_smoothing_group_normals(tmp_path):
    v, f = _roof()
    # Faces 0 and 1 share group 1: the ridge vertices 1 get one averaged normal; face 2
    # (group 2) meets face 1 along edge 1-5 but does not smooth with it.
    n = smoothing_normals(v, f, np.array([1, 1, 2], np.uint32))
    n0, n1, n2 = (_unit(np.cross(v[b] - v[a], v[c] - v[a])) for a, b, c in f)
    a0 = np.cross(v[1] - v[0], v[2] - v[0])
    a1 = np.cross(v[4] - v[1], v[5] - v[1])
    np.testing.assert_allclose(n[0, 1], _unit(a0 + a1))  # vertex 1 in face 0
    np.testing.assert_allclose(n[1, 0], _unit(a0 + a1))  # vertex 1 in face 1
    np.testing.assert_allclose(n[0, 0], n0)  # vertex 0 only in face 0
    np.testing.assert_allclose(n[2, 0], n2)  # face 2 stays flat
    np.testing.assert_allclose(n[1, 2], n1)
    # Group 0: every face flat.
    flat = smoothing_normals(v, f, np.zeros(3, np.uint32))
    np.testing.assert_allclose(flat[0], [n0] * 3)
    np.testing.assert_allclose(flat[1], [n1] * 3)
    # Shared bits are not transitive: groups 1, 3, 2 around one vertex.
    fan_v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.5], [-1, 0, 0], [0, -1, 0.5]], float)
    fan_f = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4]])
    c = [np.cross(fan_v[b] - fan_v[a], fan_v[cc] - fan_v[a]) for a, b, cc in fan_f]
    fan = smoothing_normals(fan_v, fan_f, np.array([1, 3, 2], np.uint32))
    np.testing.assert_allclose(fan[0, 0], _unit(c[0] + c[1]))
    np.testing.assert_allclose(fan[1, 0], _unit(c[0] + c[1] + c[2]))
    np.testing.assert_allclose(fan[2, 0], _unit(c[1] + c[2]))


def test_smoothing_splits_vertices_in_objects(tmp_path):
    v, f = _roof()
    for groups, n_vertices in (([1, 1, 1], 5), ([1, 1, 2], 8), ([0, 0, 0], 9)):
        data = ex.build_3ds([ex.ExportMesh("roof", v, f, None, groups)])
        (o,) = mesh_objects(parse_3ds(data))
        # Same corners as written; vertices split where the groups break.
        np.testing.assert_array_equal(o.positions[o.triangles], v[f].astype(np.float32))
        assert len(o.positions) == n_vertices, groups
        np.testing.assert_allclose(np.linalg.norm(o.normals, axis=1), 1.0)


def test_objects_split_by_material():
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    mats = [ex.ExportMaterial("a", (1, 0, 0)), ex.ExportMaterial("b", (0, 1, 0))]
    data = ex.build_3ds([ex.ExportMesh("quad", v, [[0, 1, 2], [0, 2, 3]], None, [1, 1],
                                       [("a", [0]), ("b", [1])])], mats)
    a, b = mesh_objects(parse_3ds(data))
    assert (a.name, b.name) == ("quad:a", "quad:b")
    assert a.material.color.tolist() == [1, 0, 0] and len(a.triangles) == 1
    # Smoothing across the material boundary is kept: the shared edge has one normal.
    np.testing.assert_allclose(a.normals, [[0, 0, 1]] * 3)
    # Faces with no material group get the default material.
    data = ex.build_3ds([ex.ExportMesh("quad", v, [[0, 1, 2], [0, 2, 3]], None, [1, 1],
                                       [("a", [0])])], mats)
    a, rest = mesh_objects(parse_3ds(data))
    assert rest.name == "quad:default" and rest.material.name == "default"


def _hand_built() -> bytes:
    """Bytes written out by hand (no exporter): a self-illuminated triangle above a quad."""
    def ck(cid, body):
        return struct.pack("<HI", cid, 6 + len(body)) + body

    mat = ck(0xAFFF, ck(0xA000, b"lamp\0")
             + ck(0xA020, ck(0x0011, bytes([255, 255, 255])))
             + ck(0xA084, ck(0x0030, struct.pack("<h", 100))))
    tri_v = struct.pack("<H9f", 3, 0, 0, 2, 0, 1, 2, 1, 0, 2)  # faces down (-z)
    tri_f = struct.pack("<H4H", 1, 0, 1, 2, 0) + ck(0x4130, b"lamp\0" + struct.pack("<HH", 1, 0))
    tri = ck(0x4000, b"Tri\0" + ck(0x4100, ck(0x4110, tri_v) + ck(0x4120, tri_f)))
    quad_v = struct.pack("<H12f", 4, -1, -1, 0, 1, -1, 0, 1, 1, 0, -1, 1, 0)
    quad_f = struct.pack("<H8H", 2, 0, 1, 2, 7, 0, 2, 3, 7)
    uv = struct.pack("<H8f", 4, 0, 0, 1, 0, 1, 1, 0, 1)
    quad = ck(0x4000, b"Floor\0" + ck(0x4100, ck(0x4110, quad_v) + ck(0x4140, uv)
                                     + ck(0x4120, quad_f)))
    return ck(0x4D4D, ck(0x0002, struct.pack("<I", 3)) + ck(0x3D3D, mat + tri + quad))


def test_hand_built_file(tmp_path):
    f = tmp_path / "hand.3ds"
    f.write_bytes(_hand_built())
    s = load(f)
    (light,) = s.lights
    assert light.name == "Tri" and light.kind == "area"
    assert light.area == pytest.approx(0.5) and light.intensity == 1.0
    np.testing.assert_allclose(light.normal, [0, 0, -1])
    np.testing.assert_allclose(light.center, [1 / 3, 1 / 3, 2])
    (floor,) = s.objects
    assert floor.name == "Floor" and floor.material.name == "default"
    np.testing.assert_array_equal(floor.triangles, [[0, 1, 2], [0, 2, 3]])
    np.testing.assert_array_equal(floor.positions[:, :2], [[-1, -1], [1, -1], [1, 1], [-1, 1]])
    np.testing.assert_array_equal(floor.normals, [[0, 0, 1]] * 4)  # flat: no smoothing chunk
    np.testing.assert_array_equal(floor.uvs, [[0, 0], [1, 0], [1, 1], [0, 1]])


def _patch(data: bytes, at: int, fmt: str, value) -> bytes:
    b = bytearray(data)
    struct.pack_into(fmt, b, at, value)
    return bytes(b)


def _chunks(data: bytes) -> list[tuple[int, int, int]]:
    """(id, offset, length) of every chunk of a valid file, walking its containers."""
    found = []

    def walk(start: int, end: int) -> None:
        pos = start
        while pos + 6 <= end:
            c, length = struct.unpack_from("<HI", data, pos)
            found.append((c, pos, length))
            body = pos + 6
            if c == 0x4000:
                body = data.index(b"\0", body) + 1
            elif c == 0x4120:
                body += 2 + 8 * struct.unpack_from("<H", data, body)[0]
            if c in (0x4D4D, 0x3D3D, 0xAFFF, 0x4000, 0x4100, 0x4120):
                walk(body, pos + length)
            pos += length

    walk(0, len(data))
    return found


def _find(data: bytes, cid: int, nth: int = 0) -> int:
    """Offset of the ``nth`` chunk header with id ``cid``."""
    return [p for c, p, _ in _chunks(data) if c == cid][nth]


def _truncate(data: bytes, cut: int) -> bytes:
    """``data`` cut at ``cut`` with every chunk that spans the cut shortened to end there,
    so the reader walks down to the chunk the cut falls in."""
    b = bytearray(data[:cut])
    for _, pos, length in _chunks(data):
        if pos + 6 <= cut < pos + length:
            struct.pack_into("<I", b, pos + 2, cut - pos)
    return bytes(b)


def _corruptions(data: bytes):
    """(name, corrupt bytes, chunk id expected in the message, its offset)."""
    edit = _find(data, 0x3D3D)
    verts = _find(data, 0x4110)
    faces = _find(data, 0x4120)
    name = _find(data, 0x4000)
    group = _find(data, 0x4130)
    uvs = _find(data, 0x4140)
    mat_name = _find(data, 0xA000)
    yield "zero length", _patch(data, edit + 6 + 2, "<I", 0), None, edit + 6
    yield "length past parent", _patch(data, verts + 2, "<I", 10**6), 0x4110, verts
    yield "length past end of file", _patch(data, 2, "<I", len(data) + 1), 0x4D4D, 0
    yield "vertex count too large", _patch(data, verts + 6, "<H", 60000), 0x4110, verts
    yield "face count too large", _patch(data, faces + 6, "<H", 60000), 0x4120, faces
    yield "face index out of range", _patch(data, faces + 8, "<H", 999), 0x4120, faces
    yield "nan vertex", _patch(data, verts + 8, "<f", float("nan")), 0x4110, verts
    yield "uv count", _patch(data, uvs + 6, "<H", 3), 0x4140, uvs
    yield "non-utf8 name", _patch(data, name + 6, "<B", 0xFF), 0x4000, name
    b = bytearray(data)
    end = data.index(b"\0", mat_name + 6)
    b[mat_name + 6:end + 1] = b"x" * (end + 1 - mat_name - 6)  # no terminating NUL
    yield "unterminated name", bytes(b), 0xA000, mat_name
    b = bytearray(data)
    b[group + 6:group + 10] = b"zzzz"  # the group names an undefined material
    yield "unknown material", bytes(b), 0x4130, group
    yield "not a 3ds file", _patch(data, 0, "<H", 0x1234), 0x1234, 0
    yield "no edit chunk", _patch(data, edit, "<H", 0x7777), 0x4D4D, 0


def test_corrupt_files_name_chunk_and_offset(tmp_path):
    data = _sample_file(tmp_path)
    f = tmp_path / "bad.3ds"
    for name, bad, cid, offset in _corruptions(data):
        f.write_bytes(bad)
        with pytest.raises(SceneError) as e:
            load(f)
        msg = str(e.value)
        assert msg.startswith(str(f)), (name, msg)
        assert f"offset {offset}" in msg, (name, msg)
        if cid is not None:
            assert f"chunk 0x{cid:04X}" in msg, (name, msg)
        assert e.value.offset == offset


def _scene_from_bytes(data: bytes, name: str = "mem.3ds") -> Scene:
    """What ``load`` does with a .3ds file, from bytes (no file I/O per example; the
    texture, when a material names it, is a fixed 2 x 2 image)."""
    t = parse_3ds(data, name)
    tex = {m.name: np.zeros((2, 2, 3), np.uint8) for m in t.materials.values() if m.texture}
    return model_scene(mesh_objects(t, tex), t.cameras[0] if t.cameras else None,
                       source=Path(name))


def test_truncation_at_every_cut_point():
    """Cut the file anywhere, and also cut it with the lengths of the chunks it cuts through
    patched to the cut (so the reader descends and meets the truncated record): a
    SceneError or, where the cut leaves whole records, a valid scene of what is left."""
    data = _sample_bytes()
    kinds = set()
    for cut in range(len(data)):
        for patch in (False, True):
            b = _truncate(data, cut) if patch else data[:cut]
            try:
                assert isinstance(_scene_from_bytes(b), Scene)
            except SceneError as e:
                assert str(e).startswith("mem.3ds: ")
                kinds.add(re.sub(r"\d+", "N", e.detail)[:30])
    assert len(kinds) >= 20  # the patched cuts reach most of the checks


def test_missing_texture_and_no_light(tmp_path):
    data = _sample_file(tmp_path)
    f = tmp_path / "m.3ds"
    f.write_bytes(data)
    (tmp_path / "tex.png").unlink()
    with pytest.raises(SceneError, match="tex.png.*not found") as e:
        load(f)
    assert "material 'wood'" in str(e.value)
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    f.write_bytes(ex.build_3ds([ex.ExportMesh("Light01", v, [[0, 1, 2]])]))
    with pytest.raises(SceneError, match="no light.*light_pattern"):
        load(f, default_light=False)


def test_texture_name_case_insensitive(tmp_path):
    data = _sample_file(tmp_path)
    (tmp_path / "tex.png").rename(tmp_path / "TEX.PNG")
    f = tmp_path / "m.3ds"
    f.write_bytes(data)
    s = load(f)
    assert s.objects[0].material.texture_file == tmp_path / "TEX.PNG"


def test_big_mesh_is_split_by_the_exporter(tmp_path):
    n = 200  # 201 x 201 = 40401 vertices, 80000 faces > 65535
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1))
    v = np.stack([i.ravel(), j.ravel(), np.zeros(i.size)], 1).astype(float)
    a = (j[:-1, :-1] * (n + 1) + i[:-1, :-1]).ravel()
    f = np.concatenate([np.stack([a, a + 1, a + n + 2], 1), np.stack([a, a + n + 2, a + n + 1], 1)])
    t = parse_3ds(ex.build_3ds([ex.ExportMesh("grid", v, f, None, np.ones(len(f)))]))
    assert len(t.meshes) == 4 and all(len(m.faces) <= 65535 for m in t.meshes)
    corners = np.concatenate([m.vertices[m.faces] for m in t.meshes])
    np.testing.assert_array_equal(corners, v[f])


def test_exporter_scene_camera_round_trip(tmp_path):
    src = Path(__file__).resolve().parents[2] / "scenes" / "cornell.toml"
    s = load(src)
    out = ex.scene_to_3ds(s, tmp_path / "cornell.3ds")
    back = load_model_scene(out, camera_size=s.camera.size)
    c, d = s.camera, back.camera
    np.testing.assert_allclose(d.eye, c.eye, atol=1e-6)
    np.testing.assert_allclose(d.target, c.target, atol=1e-6)
    assert d.fov_y == pytest.approx(c.fov_y, abs=1e-4)
    assert d.near == pytest.approx(c.near) and d.far == pytest.approx(c.far)
    fwd = _unit(c.target - c.eye)
    up = _unit(c.up - (c.up @ fwd) * fwd)
    np.testing.assert_allclose(d.up, up, atol=1e-6)
    rolled = tmp_path / "roll.3ds"
    rolled.write_bytes(ex.build_3ds(
        [ex.ExportMesh("lamp", np.array([[0, 0, 2], [0, 1, 2], [1, 0, 2]], float),
                       [[0, 1, 2]], None, [1], [("e", [0])]),
         ex.ExportMesh("floor", np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float),
                       [[0, 1, 2]])],
        [ex.ExportMaterial("e", self_illum=100)],
        [ex.ExportCamera("c", (0, -5, 0), (0, 0, 0), roll=90.0)]))
    # Roll 90 about the view direction +y turns up from +z to -x... right-handed: z -> -x.
    np.testing.assert_allclose(load(rolled).camera.up, [1, 0, 0], atol=1e-6)
    assert [o.name for o in back.objects] == [o.name for o in s.objects]
    for o, p in zip(s.objects, back.objects, strict=True):
        np.testing.assert_allclose(p.positions[p.triangles], o.positions[o.triangles],
                                   atol=1e-6)
        np.testing.assert_allclose(p.normals[p.triangles], o.normals[o.triangles], atol=1e-6)
        np.testing.assert_allclose(p.material.color, o.material.color, atol=1e-7)
        assert p.material.shininess == pytest.approx(o.material.shininess, rel=1e-6)
    assert back.lights[0].area == pytest.approx(s.lights[0].area, rel=1e-6)


_BASE = _sample_bytes()


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz")
    _sample_file(d)  # the texture the file names
    return d


@given(flips=st.lists(st.tuples(st.integers(0, len(_BASE) * 8 - 1)), max_size=6),
       cut=st.integers(0, len(_BASE)), patch_main=st.booleans())
def test_fuzz_bit_flips_and_truncation(fuzz_dir, flips, cut, patch_main):
    """Random bit flips and a truncation: a valid Scene or a SceneError, quickly."""
    b = bytearray(_BASE)
    for (bit,) in flips:
        b[bit // 8] ^= 1 << (bit % 8)
    b = bytes(b[:cut])
    if patch_main and len(b) >= 6:
        b = _patch(b, 2, "<I", len(b))
    f = fuzz_dir / "fuzz.3ds"
    f.write_bytes(b)
    t = time.perf_counter()
    try:
        s = load(f)
    except SceneError as e:
        assert str(e).startswith(str(f))
    else:
        assert isinstance(s, Scene)
    assert time.perf_counter() - t < 2.0


@given(st.binary(max_size=300))
def test_fuzz_random_chunks(body):
    """Arbitrary bytes inside a valid MAIN/EDIT frame."""
    def ck(cid, payload):
        return struct.pack("<HI", cid, 6 + len(payload)) + payload

    try:
        _scene_from_bytes(ck(0x4D4D, ck(0x3D3D, body)), "fuzz.3ds")
    except SceneError as e:
        assert str(e).startswith("fuzz.3ds: ")


@given(st.data())
def test_fuzz_bit_flips_in_memory(data):
    """Many more bit flips, from bytes: a Scene or a SceneError."""
    b = bytearray(_BASE)
    for bit in data.draw(st.lists(st.integers(0, len(_BASE) * 8 - 1), min_size=1,
                                  max_size=40)):
        b[bit // 8] ^= 1 << (bit % 8)
    try:
        assert isinstance(_scene_from_bytes(bytes(b)), Scene)
    except SceneError as e:
        assert str(e).startswith("mem.3ds: ")


def test_read_3ds_missing_file(tmp_path):
    with pytest.raises(SceneError, match="cannot read"):
        read_3ds(tmp_path / "nope.3ds")
