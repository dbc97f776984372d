"""Write 3D Studio .3ds files: scenes (``scene_to_3ds``) or explicit meshes
(``build_3ds``), with materials, smoothing groups, uvs, texture names and a camera.

``python tools/export_3ds.py scene -o out.3ds`` converts a scene file with it; it made
``scenes/*.3ds`` and the reader's test files.  The chunks written are the
ones ``softocc.scene.tds`` reads (see its docstring).  Limits of the format: at most 65535
vertices and 65535 faces per mesh (bigger objects are split into several meshes named
``name.1``, ``name.2``...), vertices float32, one material per face.  A scene's lights
become meshes with a fully self-illuminated material (``A084`` 100 %) of the light's
color: the reader takes them back as lights, but the light kind (omni is recovered from
closed meshes), angle and intensity are not part of the format.  Object normals are not
stored: every face is written in smoothing group 1, so the reader recomputes
area-weighted normals over the vertices the faces share (exactly the scene's normals for
meshes whose normals were area-weighted; split vertices stay split).
"""

from __future__ import annotations

import math
import os
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .model import Scene
from .tds import fov_x_to_lens

MAX_COUNT = 65535


@dataclass
class ExportMaterial:
    """A .3ds material: colors RGB in [0, 1]; ``shininess`` and ``self_illum`` percent
    (0..100); ``texture`` the file name written in the texture map chunk (as given);
    ``color_chunk``: "float" writes 0x0010 (+ 0x0013), "byte" 0x0011 (+ 0x0012);
    ``percent_chunk``: "int" (0x0030) or "float" (0x0031)."""

    name: str
    diffuse: Sequence[float] = (0.8, 0.8, 0.8)
    specular: Sequence[float] = (0.0, 0.0, 0.0)
    ambient: Sequence[float] = (0.0, 0.0, 0.0)
    shininess: float = 0.0
    self_illum: float = 0.0
    texture: str | None = None
    two_sided: bool = False
    color_chunk: str = "float"
    percent_chunk: str = "int"


@dataclass
class ExportMesh:
    """A .3ds triangle mesh: ``vertices`` (N, 3), ``faces`` (M, 3), ``uvs`` (N, 2) or
    None, ``smoothing`` (M,) uint32 group bits or None (no 0x4150 chunk: all flat),
    ``materials``: [(material name, face indices)], ``matrix`` (4, 3) written as 0x4160
    (default identity)."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    uvs: np.ndarray | None = None
    smoothing: np.ndarray | None = None
    materials: list[tuple[str, Sequence[int]]] = field(default_factory=list)
    matrix: np.ndarray | None = None


@dataclass
class ExportCamera:
    """A .3ds camera: ``position``, ``target`` (3,), ``roll`` degrees, ``lens`` mm,
    optional ``near`` / ``far`` (written as the 0x4720 ranges chunk)."""

    name: str
    position: Sequence[float]
    target: Sequence[float]
    roll: float = 0.0
    lens: float = 43.456
    near: float | None = None
    far: float | None = None


def chunk(cid: int, *parts: bytes) -> bytes:
    """One chunk: id, length (header included), then ``parts``."""
    body = b"".join(parts)
    return struct.pack("<HI", cid, 6 + len(body)) + body


def cstring(s: str) -> bytes:
    """``s`` as UTF-8 with its terminating NUL."""
    return s.encode("utf-8") + b"\0"


def _color(cid: int, rgb: Sequence[float], kind: str) -> bytes:
    c = np.clip(np.asarray(rgb, dtype=np.float64), 0.0, 1.0)
    if kind == "byte":
        b = bytes(int(round(v * 255)) for v in c)
        return chunk(cid, chunk(0x0011, b), chunk(0x0012, b))
    f = struct.pack("<3f", *c)
    return chunk(cid, chunk(0x0010, f), chunk(0x0013, f))


def _percent(cid: int, value: float, kind: str) -> bytes:
    if kind == "float":
        return chunk(cid, chunk(0x0031, struct.pack("<f", value)))
    return chunk(cid, chunk(0x0030, struct.pack("<h", int(round(value)))))


def material_chunk(m: ExportMaterial) -> bytes:
    """The 0xAFFF chunk of ``m``."""
    parts = [chunk(0xA000, cstring(m.name)),
             _color(0xA010, m.ambient, m.color_chunk),
             _color(0xA020, m.diffuse, m.color_chunk),
             _color(0xA030, m.specular, m.color_chunk),
             _percent(0xA040, m.shininess, m.percent_chunk),
             _percent(0xA084, m.self_illum, m.percent_chunk)]
    if m.two_sided:
        parts.append(chunk(0xA081))
    if m.texture:
        parts.append(chunk(0xA200, chunk(0x0030, struct.pack("<h", 100)),
                           chunk(0xA300, cstring(m.texture))))
    return chunk(0xAFFF, *parts)


def _mesh_pieces(mesh: ExportMesh) -> list[ExportMesh]:
    """``mesh`` split so each piece has at most 65535 vertices and faces."""
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    if len(v) <= MAX_COUNT and len(f) <= MAX_COUNT:
        return [mesh]
    face_mat = np.full(len(f), -1)
    for k, (_, idx) in enumerate(mesh.materials):
        face_mat[np.asarray(idx, dtype=np.int64)] = k
    pieces = []
    step = MAX_COUNT // 3  # at most 3 new vertices per face: always fits
    for n, lo in enumerate(range(0, len(f), step), 1):
        sel = np.arange(lo, min(len(f), lo + step))
        used, inv = np.unique(f[sel].reshape(-1), return_inverse=True)
        mats = [(name, np.flatnonzero(face_mat[sel] == k))
                for k, (name, _) in enumerate(mesh.materials)]
        pieces.append(ExportMesh(
            f"{mesh.name}.{n}", v[used], inv.reshape(-1, 3),
            None if mesh.uvs is None else np.asarray(mesh.uvs)[used],
            None if mesh.smoothing is None else np.asarray(mesh.smoothing)[sel],
            [(name, idx) for name, idx in mats if len(idx)], mesh.matrix))
    return pieces


def mesh_chunk(mesh: ExportMesh) -> bytes:
    """The 0x4000 named-object chunk (with its 0x4100 triangle mesh) of ``mesh``."""
    v = np.asarray(mesh.vertices, dtype="<f4")
    f = np.asarray(mesh.faces, dtype=np.int64)
    if len(v) > MAX_COUNT or len(f) > MAX_COUNT:
        raise ValueError(f"mesh {mesh.name!r}: .3ds holds at most {MAX_COUNT} vertices and "
                         "faces per mesh (use build_3ds, which splits)")
    parts = [chunk(0x4110, struct.pack("<H", len(v)), v.tobytes())]
    if mesh.uvs is not None:
        uv = np.asarray(mesh.uvs, dtype="<f4")
        parts.append(chunk(0x4140, struct.pack("<H", len(uv)), uv.tobytes()))
    matrix = np.eye(4, 3) if mesh.matrix is None else np.asarray(mesh.matrix)
    parts.append(chunk(0x4160, np.asarray(matrix, dtype="<f4").tobytes()))
    rec = np.zeros((len(f), 4), dtype="<u2")
    rec[:, :3] = f
    rec[:, 3] = 0x7  # all three edges visible
    sub = []
    for name, idx in mesh.materials:
        idx = np.asarray(idx, dtype="<u2")
        sub.append(chunk(0x4130, cstring(name), struct.pack("<H", len(idx)), idx.tobytes()))
    if mesh.smoothing is not None:
        sub.append(chunk(0x4150, np.asarray(mesh.smoothing, dtype="<u4").tobytes()))
    parts.append(chunk(0x4120, struct.pack("<H", len(f)), rec.tobytes(), *sub))
    return chunk(0x4000, cstring(mesh.name), chunk(0x4100, *parts))


def camera_chunk(cam: ExportCamera) -> bytes:
    """The 0x4000 named-object chunk holding the 0x4700 camera ``cam``."""
    body = struct.pack("<8f", *cam.position, *cam.target, cam.roll, cam.lens)
    sub = [] if cam.near is None or cam.far is None else [
        chunk(0x4720, struct.pack("<2f", cam.near, cam.far))]
    return chunk(0x4000, cstring(cam.name), chunk(0x4700, body, *sub))


def build_3ds(meshes: Sequence[ExportMesh], materials: Sequence[ExportMaterial] = (),
              cameras: Sequence[ExportCamera] = ()) -> bytes:
    """The bytes of a .3ds file: MAIN(version 3, EDIT(mesh version, materials, meshes,
    cameras))."""
    edit = [chunk(0x3D3E, struct.pack("<I", 3)), chunk(0x0100, struct.pack("<f", 1.0))]
    edit += [material_chunk(m) for m in materials]
    edit += [mesh_chunk(p) for m in meshes for p in _mesh_pieces(m)]
    edit += [camera_chunk(c) for c in cameras]
    return chunk(0x4D4D, chunk(0x0002, struct.pack("<I", 3)), chunk(0x3D3D, *edit))


def write_3ds(path: str | Path, meshes: Sequence[ExportMesh],
              materials: Sequence[ExportMaterial] = (),
              cameras: Sequence[ExportCamera] = ()) -> Path:
    """Write ``build_3ds(meshes, materials, cameras)`` to ``path``; returns the path."""
    path = Path(path)
    path.write_bytes(build_3ds(meshes, materials, cameras))
    return path


def camera_roll(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> float:
    """The 3DS roll (degrees) that turns the reader's reference up vector (world z made
    perpendicular to the view, or y looking along z) into ``up``."""
    d = (target - eye) / np.linalg.norm(target - eye)
    ref = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.999 else np.array([0.0, 1.0, 0.0])
    ref = ref - (ref @ d) * d
    ref /= np.linalg.norm(ref)
    u = up - (up @ d) * d
    u /= np.linalg.norm(u)
    return math.degrees(math.atan2(np.cross(ref, u) @ d, ref @ u))


def scene_to_3ds(scene: Scene, path: str | Path) -> Path:
    """Write ``scene`` as a .3ds file: each object a mesh with its uvs and its own
    material (name, color, specular, shininess as a float percentage = exponent / 1.28
    capped at 100, texture file relative to ``path``, two-sided flag); each light a mesh
    with a 100 % self-illuminated material of its color; the camera (its vertical field
    of view and aspect give the lens).  Returns the path written."""
    path = Path(path)
    meshes, materials = [], []
    used: set[str] = set()

    def material_name(base: str) -> str:
        name, k = base, 1
        while name in used:
            k += 1
            name = f"{base}#{k}"
        used.add(name)
        return name

    for o in scene.objects:
        m = o.material
        tex = None
        if m.texture is not None and m.texture_file is not None:
            tex = os.path.relpath(m.texture_file, path.parent).replace(os.sep, "/")
        mname = material_name(m.name)
        materials.append(ExportMaterial(
            mname, m.color, m.specular, shininess=min(100.0, m.shininess / 1.28),
            self_illum=0.0, texture=tex, two_sided=o.two_sided,
            percent_chunk="float"))  # float percent: the exponent survives the round trip
        meshes.append(ExportMesh(o.name, o.positions, o.triangles, o.uvs,
                                 np.ones(len(o.triangles), np.uint32),
                                 [(mname, np.arange(len(o.triangles)))]))
    for lt in scene.lights:
        mname = material_name(f"{lt.name}_emitter")
        color = np.clip(np.asarray(lt.color) / max(float(np.max(lt.color)), 1e-30), 0, 1)
        materials.append(ExportMaterial(mname, color, self_illum=100.0,
                                        two_sided=lt.two_sided))
        meshes.append(ExportMesh(lt.name, lt.positions, lt.triangles, None,
                                 np.ones(len(lt.triangles), np.uint32),
                                 [(mname, np.arange(len(lt.triangles)))]))
    cameras = []
    c = scene.camera
    if c is not None:
        w, h = c.size
        fov_x = math.degrees(2 * math.atan(math.tan(math.radians(c.fov_y) / 2) * w / h))
        cameras.append(ExportCamera("camera", c.eye, c.target,
                                    camera_roll(c.eye, c.target, c.up), fov_x_to_lens(fov_x),
                                    c.near, c.far))
    return write_3ds(path, meshes, materials, cameras)
