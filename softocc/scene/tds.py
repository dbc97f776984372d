"""A small, bounds-checked reader for Autodesk 3D Studio ``.3ds`` files (no library).

A .3ds file is a tree of chunks: ``id`` (u16) and ``length`` (u32, including the 6-byte
header), little-endian, then the chunk's data and sub-chunks.  What is read:

========= ===================================================================
``4D4D``  MAIN; ``0002`` version
``3D3D``  EDIT (the 3D editor data); ``0100`` master scale (read, not applied)
``AFFF``  material: ``A000`` name, ``A010`` ambient, ``A020`` diffuse,
          ``A030`` specular (each a color sub-chunk: ``0010`` float RGB,
          ``0011`` byte RGB, ``0012`` linear byte RGB, ``0013`` linear float RGB —
          a linear variant wins when both are present; values are used as
          stored), ``A040`` shininess, ``A084`` self-illumination (percent
          sub-chunks ``0030`` int16 / ``0031`` float, 0..100), ``A080`` the old
          self-illumination flag (100 % when there is no ``A084``), ``A081``
          two-sided, ``A200`` texture map with ``A300`` its file name.
          ``A08A`` is MAT_XPFALLIN (transparency falloff), not self-illumination,
          and is skipped like every other chunk not listed here.
``4000``  named object (a name, then): ``4100`` triangle mesh with ``4110``
          vertices (u16 count, float32 xyz), ``4120`` faces (u16 count, u16 a b c
          flags) holding ``4130`` face material groups (material name, u16
          count, u16 face indices) and ``4150`` smoothing groups (u32 per face),
          ``4140`` uvs (u16 count = vertex count, float32 uv), ``4160`` the mesh
          matrix; ``4700`` camera (eye, target, roll degrees, lens mm; ``4720``
          ranges: near, far)
========= ===================================================================

**The mesh matrix (4160) is not applied.**  3D Studio stores vertices already in world
coordinates; the matrix is the object's local frame (the pivot the keyframer animates
about), so applying it would move the mesh twice.  It is read and kept in
``TdsMesh.matrix``.  Keyframer data (``B000``), 3DS point and spot lights (``4600``: they
are not area lights — mark emitters with self-illumination instead) and any unknown chunk
are skipped by their length.

Every length and count is checked against the bytes its parent holds; a chunk shorter
than its header (length < 6, so no loop can stall on it), a length past its parent's end,
a count whose records do not fit, a face index past the vertex count, a name without its
terminating NUL or not UTF-8, a non-finite number, or a reference to a material that is
not defined all raise ``SceneError`` naming the file, the chunk id and its byte offset.
Bytes after the MAIN chunk are ignored.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..geometry import normalize_rows, triangle_cross
from .model import Material, Object, SceneError, unique_names

MAIN, VERSION, EDIT, MESH_VERSION, MASTER_SCALE = 0x4D4D, 0x0002, 0x3D3D, 0x3D3E, 0x0100
COLOR_F, COLOR_24, LIN_COLOR_24, LIN_COLOR_F = 0x0010, 0x0011, 0x0012, 0x0013
INT_PERCENT, FLOAT_PERCENT = 0x0030, 0x0031
MATERIAL, MAT_NAME, MAT_AMBIENT, MAT_DIFFUSE, MAT_SPECULAR = 0xAFFF, 0xA000, 0xA010, 0xA020, 0xA030
MAT_SHININESS, MAT_SELF_ILLUM, MAT_TWO_SIDE, MAT_SELF_ILPCT = 0xA040, 0xA080, 0xA081, 0xA084
MAT_TEXMAP, MAT_MAPNAME = 0xA200, 0xA300
NAMED_OBJECT, TRIMESH, POINT_ARRAY, FACE_ARRAY = 0x4000, 0x4100, 0x4110, 0x4120
MSH_MAT_GROUP, TEX_VERTS, SMOOTH_GROUP, MESH_MATRIX = 0x4130, 0x4140, 0x4150, 0x4160
CAMERA, CAM_RANGES = 0x4700, 0x4720

# 3ds shininess is a percentage; it maps onto a Phong exponent in [0, 128] (GL's range).
SHININESS_EXPONENT_PER_PERCENT = 1.28

# Above this many (vertex, smoothing-group) pairs per batch the smoothing computation
# works in batches, so a pathological file costs time, not memory.
_PAIR_BATCH = 4_000_000


@dataclass
class TdsMaterial:
    """A material as stored: colors linear RGB in [0, 1], ``shininess`` and
    ``self_illum`` percent in [0, 100], ``texture`` the texture map's file name."""

    name: str
    offset: int
    ambient: tuple[float, float, float] = (0.0, 0.0, 0.0)
    diffuse: tuple[float, float, float] = (0.8, 0.8, 0.8)
    specular: tuple[float, float, float] = (0.0, 0.0, 0.0)
    shininess: float = 0.0
    self_illum: float = 0.0
    two_sided: bool = False
    texture: str | None = None


@dataclass
class TdsMesh:
    """One triangle mesh (chunk 4100) of a named object, as stored.

    ``vertices`` (N, 3) float64 (stored float32, world units), ``faces`` (M, 3) int64,
    ``flags`` (M,) edge-visibility flags, ``uvs`` (N, 2) or None, ``smoothing`` (M,)
    uint32 group bits or None (absent: every face flat), ``groups`` [(material name,
    (K,) face indices, chunk offset)], ``matrix`` (4, 3) rows x, y, z axes and origin,
    or None.  ``offset``: byte offset of the named-object chunk.
    """

    name: str
    offset: int
    vertices: np.ndarray
    faces: np.ndarray
    flags: np.ndarray
    uvs: np.ndarray | None = None
    smoothing: np.ndarray | None = None
    groups: list[tuple[str, np.ndarray, int]] = field(default_factory=list)
    matrix: np.ndarray | None = None


@dataclass
class TdsCamera:
    """A camera (chunk 4700): ``position``, ``target`` (3,) world units, ``roll``
    degrees about the view direction, ``lens`` focal length in mm (36 mm film width),
    ``near`` / ``far`` from chunk 4720 or None."""

    name: str
    offset: int
    position: np.ndarray
    target: np.ndarray
    roll: float
    lens: float
    near: float | None = None
    far: float | None = None


@dataclass
class TdsFile:
    """The parsed contents of a .3ds file."""

    path: Path | None
    version: int | None = None
    master_scale: float | None = None
    materials: dict[str, TdsMaterial] = field(default_factory=dict)
    meshes: list[TdsMesh] = field(default_factory=list)
    cameras: list[TdsCamera] = field(default_factory=list)


class _Chunk(NamedTuple):
    cid: int
    offset: int  # of the header
    body: int  # first byte after the header
    end: int  # one past the last byte


class _Reader:
    def __init__(self, data: bytes, path: Path | None) -> None:
        self.data = data
        self.path = path

    def err(self, msg: str, c: _Chunk | None, offset: int | None = None) -> SceneError:
        return SceneError(msg, path=self.path if self.path is not None else "<bytes>",
                          chunk=None if c is None else c.cid,
                          offset=(c.offset if c is not None else 0) if offset is None else offset)

    def children(self, c: _Chunk, start: int | None = None) -> Iterator[_Chunk]:
        """The sub-chunks of ``c`` from ``start`` (default its body) to its end."""
        pos = c.body if start is None else start
        while pos < c.end:
            if c.end - pos < 6:
                raise self.err(f"{c.end - pos} stray byte(s) at offset {pos} where a chunk "
                               "header (6 bytes) should start", c)
            cid, length = struct.unpack_from("<HI", self.data, pos)
            sub = _Chunk(cid, pos, pos + 6, pos + length)
            if length < 6:
                raise self.err(f"chunk length {length} is shorter than its 6-byte header",
                               sub)
            if length > c.end - pos:
                raise self.err(f"chunk length {length} runs past the end of its parent "
                               f"chunk 0x{c.cid:04X} (which ends at byte {c.end})", sub)
            yield sub
            pos += length

    def need(self, c: _Chunk, pos: int, n: int, what: str) -> None:
        if n < 0 or pos + n > c.end:
            raise self.err(f"{what} needs {n} bytes at byte {pos} but the chunk ends at "
                           f"byte {c.end} (truncated or a bad count)", c)

    def u16(self, c: _Chunk, pos: int, what: str) -> int:
        self.need(c, pos, 2, what)
        return struct.unpack_from("<H", self.data, pos)[0]

    def floats(self, c: _Chunk, pos: int, n: int, what: str, per: int = 1) -> np.ndarray:
        """``n`` float32 values; ``per`` > 1 names the failing record (vertex k)."""
        self.need(c, pos, 4 * n, what)
        with np.errstate(invalid="ignore"):  # signalling NaNs: reported just below
            a = np.frombuffer(self.data, dtype="<f4", count=n, offset=pos).astype(np.float64)
        if not np.isfinite(a).all():
            k = int(np.argmax(~np.isfinite(a)))
            where = f"record {k // per} value {k % per}" if per > 1 else f"value {k}"
            raise self.err(f"{what}: {where} is not finite ({a[k]})", c)
        return a

    def cstring(self, c: _Chunk, pos: int, what: str) -> tuple[str, int]:
        """A NUL-terminated UTF-8 string at ``pos``; returns it and the byte after."""
        end = self.data.find(b"\0", pos, c.end)
        if end < 0:
            raise self.err(f"{what} is not NUL-terminated within its chunk", c)
        try:
            s = self.data[pos:end].decode("utf-8")
        except UnicodeDecodeError as e:
            raise self.err(f"{what} is not valid UTF-8 ({e.reason} at byte "
                           f"{pos + e.start})", c) from None
        return s, end + 1


def read_3ds(path: str | Path) -> TdsFile:
    """Parse the .3ds file at ``path``; SceneError when it is missing or corrupt."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise SceneError(f"cannot read the file: {e.strerror or e}", path=path) from None
    return parse_3ds(data, path)


def parse_3ds(data: bytes, path: str | Path | None = None) -> TdsFile:
    """Parse .3ds ``data`` (``path`` only names it in errors) into a ``TdsFile``."""
    path = None if path is None else Path(path)
    r = _Reader(bytes(data), path)
    out = TdsFile(path)
    if len(data) < 6:
        raise r.err(f"too short for a .3ds file ({len(data)} bytes)", None, 0)
    cid, length = struct.unpack_from("<HI", data, 0)
    main = _Chunk(cid, 0, 6, length)
    if cid != MAIN:
        raise r.err(f"not a .3ds file: the first chunk is 0x{cid:04X}, expected 0x4D4D",
                    main)
    if length < 6 or length > len(data):
        raise r.err(f"chunk length {length} does not fit the file's {len(data)} bytes "
                    "(truncated?)", main)
    edit = None
    for c in r.children(main):
        if c.cid == VERSION:
            r.need(c, c.body, 4, "version")
            out.version = struct.unpack_from("<I", data, c.body)[0]
        elif c.cid == EDIT:
            if edit is not None:
                raise r.err("a second 3D editor chunk 0x3D3D", c)
            edit = c
            _read_edit(r, c, out)
    if edit is None:
        raise r.err("no 3D editor chunk (0x3D3D): the file holds no meshes", main)
    for m in out.meshes:
        for name, _, off in m.groups:
            if name not in out.materials:
                raise SceneError(f"object {m.name!r} uses material {name!r}, which the file "
                                 "does not define", path=path or "<bytes>",
                                 chunk=MSH_MAT_GROUP, offset=off)
    return out


def _read_edit(r: _Reader, edit: _Chunk, out: TdsFile) -> None:
    for c in r.children(edit):
        if c.cid == MATERIAL:
            m = _read_material(r, c)
            if m.name in out.materials:
                raise r.err(f"material {m.name!r} is defined twice", c)
            out.materials[m.name] = m
        elif c.cid == NAMED_OBJECT:
            _read_object(r, c, out)
        elif c.cid == MASTER_SCALE:
            out.master_scale = float(r.floats(c, c.body, 1, "master scale")[0])


def _read_color(r: _Reader, c: _Chunk, what: str) -> tuple[float, float, float]:
    plain = lin = None
    for s in r.children(c):
        if s.cid in (COLOR_F, LIN_COLOR_F):
            v = r.floats(s, s.body, 3, f"{what} color")
            if (v < 0).any() or (v > 1).any():
                raise r.err(f"{what} color {v.tolist()} is outside [0, 1]", s)
        elif s.cid in (COLOR_24, LIN_COLOR_24):
            r.need(s, s.body, 3, f"{what} color")
            v = np.frombuffer(r.data, np.uint8, 3, s.body) / 255.0
        else:
            continue
        if s.cid in (LIN_COLOR_F, LIN_COLOR_24):
            lin = lin if lin is not None else v
        else:
            plain = plain if plain is not None else v
    v = lin if lin is not None else plain
    if v is None:
        raise r.err(f"{what} has no color sub-chunk (0x0010-0x0013)", c)
    return (float(v[0]), float(v[1]), float(v[2]))


def _read_percent(r: _Reader, c: _Chunk, what: str) -> float:
    for s in r.children(c):
        if s.cid == INT_PERCENT:
            r.need(s, s.body, 2, what)
            v = float(struct.unpack_from("<h", r.data, s.body)[0])
        elif s.cid == FLOAT_PERCENT:
            v = float(r.floats(s, s.body, 1, what)[0])
        else:
            continue
        if not 0.0 <= v <= 100.0:
            raise r.err(f"{what} {v:g} % is outside [0, 100]", s)
        return v
    raise r.err(f"{what} has no percentage sub-chunk (0x0030 or 0x0031)", c)


def _read_material(r: _Reader, c: _Chunk) -> TdsMaterial:
    m = TdsMaterial(name="", offset=c.offset)
    named = flag_illum = has_pct = False
    for s in r.children(c):
        if s.cid == MAT_NAME:
            m.name, _ = r.cstring(s, s.body, "material name")
            named = True
        elif s.cid == MAT_AMBIENT:
            m.ambient = _read_color(r, s, "ambient")
        elif s.cid == MAT_DIFFUSE:
            m.diffuse = _read_color(r, s, "diffuse")
        elif s.cid == MAT_SPECULAR:
            m.specular = _read_color(r, s, "specular")
        elif s.cid == MAT_SHININESS:
            m.shininess = _read_percent(r, s, "shininess")
        elif s.cid == MAT_SELF_ILPCT:
            m.self_illum = _read_percent(r, s, "self-illumination")
            has_pct = True
        elif s.cid == MAT_SELF_ILLUM:
            flag_illum = True
        elif s.cid == MAT_TWO_SIDE:
            m.two_sided = True
        elif s.cid == MAT_TEXMAP:
            for t in r.children(s):
                if t.cid == MAT_MAPNAME:
                    m.texture, _ = r.cstring(t, t.body, "texture file name")
            if not m.texture:
                raise r.err("texture map has no file name (chunk 0xA300)", s)
    if not named:
        raise r.err("material has no name chunk (0xA000)", c)
    if not m.name:
        raise r.err("material name is empty", c)
    if flag_illum and not has_pct:
        m.self_illum = 100.0
    return m


def _read_object(r: _Reader, c: _Chunk, out: TdsFile) -> None:
    name, pos = r.cstring(c, c.body, "object name")
    for s in r.children(c, pos):
        if s.cid == TRIMESH:
            mesh = _read_trimesh(r, s, name, c.offset)
            if mesh is not None:
                out.meshes.append(mesh)
        elif s.cid == CAMERA:
            out.cameras.append(_read_camera(r, s, name, c.offset))


def _read_trimesh(r: _Reader, c: _Chunk, name: str, offset: int) -> TdsMesh | None:
    verts = faces = flags = uvs = smooth = matrix = None
    face_chunk = uv_chunk = None
    groups: list[tuple[str, np.ndarray, int]] = []
    for s in r.children(c):
        if s.cid == POINT_ARRAY:
            if verts is not None:
                raise r.err("a second vertex list in one mesh", s)
            n = r.u16(s, s.body, "vertex count")
            verts = r.floats(s, s.body + 2, 3 * n, f"{n} vertices", 3).reshape(n, 3)
        elif s.cid == FACE_ARRAY:
            if faces is not None:
                raise r.err("a second face list in one mesh", s)
            face_chunk = s
            n = r.u16(s, s.body, "face count")
            r.need(s, s.body + 2, 8 * n, f"{n} faces")
            rec = np.frombuffer(r.data, "<u2", 4 * n, s.body + 2).reshape(n, 4)
            faces, flags = rec[:, :3].astype(np.int64), rec[:, 3].copy()
            for t in r.children(s, s.body + 2 + 8 * n):
                if t.cid == MSH_MAT_GROUP:
                    mname, p = r.cstring(t, t.body, "material group name")
                    k = r.u16(t, p, "material group face count")
                    r.need(t, p + 2, 2 * k, f"{k} material group faces")
                    idx = np.frombuffer(r.data, "<u2", k, p + 2).astype(np.int64)
                    if k and idx.max() >= n:
                        raise r.err(f"material group {mname!r} lists face {int(idx.max())} "
                                    f"but the mesh has {n} faces", t)
                    groups.append((mname, idx, t.offset))
                elif t.cid == SMOOTH_GROUP:
                    r.need(t, t.body, 4 * n, f"smoothing groups of {n} faces")
                    smooth = np.frombuffer(r.data, "<u4", n, t.body).copy()
        elif s.cid == TEX_VERTS:
            if uvs is not None:
                raise r.err("a second uv list in one mesh", s)
            uv_chunk = s
            n = r.u16(s, s.body, "uv count")
            uvs = r.floats(s, s.body + 2, 2 * n, f"{n} uvs", 2).reshape(n, 2)
        elif s.cid == MESH_MATRIX:
            matrix = r.floats(s, s.body, 12, "mesh matrix").reshape(4, 3)
    if faces is None or len(faces) == 0:
        return None  # vertices without faces (or nothing): nothing to render
    if verts is None:
        raise r.err(f"mesh {name!r} has faces but no vertex list (0x4110)", c)
    if faces.max() >= len(verts):
        k = int(np.argmax(faces.max(axis=1)))
        raise r.err(f"face {k} refers to vertex {int(faces[k].max())} but mesh {name!r} has "
                    f"{len(verts)} vertices", face_chunk)
    if uvs is not None:
        if len(uvs) == 0:
            uvs = None
        elif len(uvs) != len(verts):
            raise r.err(f"{len(uvs)} uvs for {len(verts)} vertices in mesh {name!r}",
                        uv_chunk)
    return TdsMesh(name, offset, verts, faces, flags, uvs, smooth, groups, matrix)


def _read_camera(r: _Reader, c: _Chunk, name: str, offset: int) -> TdsCamera:
    v = r.floats(c, c.body, 8, "camera")
    if not v[7] > 0:
        raise r.err(f"camera {name!r} lens {v[7]:g} mm must be > 0", c)
    cam = TdsCamera(name, offset, v[0:3], v[3:6], float(v[6]), float(v[7]))
    for s in r.children(c, c.body + 32):
        if s.cid == CAM_RANGES:
            near, far = r.floats(s, s.body, 2, "camera ranges")
            cam.near, cam.far = float(near), float(far)
    return cam


# ---------------------------------------------------------------------------------------
# From stored meshes to scene objects.


def _vertex_pairs(group_start: np.ndarray, group_size: np.ndarray
                  ) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """All (i, j) index pairs within each group [start, start + size), in batches of about
    ``_PAIR_BATCH`` pairs (a huge group is cut into rows of i)."""
    big = group_size.astype(np.int64) ** 2 > _PAIR_BATCH
    for st, sz in zip(group_start[big], group_size[big], strict=True):
        rows = max(1, _PAIR_BATCH // int(sz))
        for i0 in range(0, int(sz), rows):
            i = np.arange(st + i0, st + min(int(sz), i0 + rows))
            yield np.repeat(i, sz), np.tile(np.arange(st, st + sz), len(i))
    group_start, group_size = group_start[~big], group_size[~big]
    cum = np.cumsum(group_size.astype(np.int64) ** 2)
    lo = 0
    while lo < len(group_size):
        base = int(cum[lo - 1]) if lo else 0
        hi = max(int(np.searchsorted(cum, base + _PAIR_BATCH, "right")), lo + 1)
        st, sz = group_start[lo:hi], group_size[lo:hi]
        rep = np.repeat(sz, sz)  # each member of a group, repeated group-size times
        i = np.repeat(np.repeat(st, sz) + _ranges(sz), rep)
        j = np.repeat(st, sz * sz) + _ranges(rep)
        yield i, j
        lo = hi


def _ranges(sizes: np.ndarray) -> np.ndarray:
    """Concatenated arange(s) for each s in ``sizes``."""
    total = int(sizes.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    starts = np.cumsum(sizes) - sizes
    return np.arange(total, dtype=np.int64) - np.repeat(starts, sizes)


def smoothing_normals(vertices: np.ndarray, faces: np.ndarray,
                      smoothing: np.ndarray | None) -> np.ndarray:
    """(M, 3, 3) unit normal at each face corner, by 3D Studio's smoothing groups.

    The corner of face f at vertex v gets the area-weighted sum of the normals of the
    faces g at v that share a smoothing-group bit with f (g = f included); a face with
    no bits (group 0, or no smoothing chunk) is flat.  Corners whose sum vanishes
    (degenerate faces) take the vertex's all-face normal, else +z.
    """
    m = len(faces)
    cross = triangle_cross(vertices, faces)
    with np.errstate(over="ignore", invalid="ignore"):
        cross = np.where(np.isfinite(cross), cross, 0.0)
    sm = np.zeros(m, np.uint32) if smoothing is None else np.asarray(smoothing, np.uint32)
    cv = faces.reshape(-1).astype(np.int64)
    cf = np.repeat(np.arange(m), 3)
    cm = sm[cf].astype(np.int64)
    acc = cross[cf].copy()  # flat corners: the own face only
    smooth = cm != 0
    if smooth.any():
        # Sum the faces per (vertex, group mask), then combine the masks at each vertex
        # that share a bit: identical sets of contributing faces give bitwise-identical
        # sums, so split vertices are shared exactly where the groups say.
        keys = (cv[smooth] << 32) | cm[smooth]
        uk, inv = np.unique(keys, return_inverse=True)
        inv = inv.reshape(-1)
        s = np.zeros((len(uk), 3))
        np.add.at(s, inv, cross[cf[smooth]])
        uv, um = uk >> 32, uk & 0xFFFFFFFF
        starts = np.flatnonzero(np.r_[True, uv[1:] != uv[:-1]])
        sizes = np.diff(np.r_[starts, len(uk)])
        n = np.zeros_like(s)
        for i, j in _vertex_pairs(starts, sizes):
            use = (um[i] & um[j]) != 0
            np.add.at(n, i[use], s[j[use]])
        acc[smooth] = n[inv]
    vert = np.zeros((len(vertices), 3))
    np.add.at(vert, cv, cross[cf])
    out = normalize_rows(acc, fallback=(np.nan, np.nan, np.nan))
    bad = np.isnan(out[:, 0])
    if bad.any():
        out[bad] = normalize_rows(vert[cv[bad]])
    return out.reshape(m, 3, 3)


def _split_corners(vertices: np.ndarray, faces: np.ndarray, corner_normals: np.ndarray,
                   uvs: np.ndarray | None) -> tuple[np.ndarray, ...]:
    """Vertices split where corner normals differ: (positions, triangles, normals, uvs),
    new vertices in order of first use."""
    cv = faces.reshape(-1)
    cn = corner_normals.reshape(-1, 3)
    rows = np.column_stack([cv.astype(np.float64), cn])
    _, first, inv = np.unique(rows, axis=0, return_index=True, return_inverse=True)
    inv = inv.reshape(-1)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    keep = first[order]
    tri = rank[inv].reshape(-1, 3).astype(np.int32)
    src = cv[keep]
    return (vertices[src], tri, cn[keep], None if uvs is None else uvs[src])


def material_from_tds(m: TdsMaterial, texture: np.ndarray | None = None,
                      texture_file: Path | None = None) -> Material:
    """A scene ``Material``: diffuse -> color, shininess percent -> Phong exponent
    (x 1.28), emission = self-illumination fraction x diffuse color."""
    d = np.asarray(m.diffuse)
    return Material(name=m.name, color=d, specular=np.asarray(m.specular),
                    shininess=m.shininess * SHININESS_EXPONENT_PER_PERCENT,
                    texture=texture, emission=d * (m.self_illum / 100.0),
                    texture_file=texture_file)


def mesh_objects(tds: TdsFile, textures: Mapping[str, np.ndarray] | None = None,
                 texture_files: Mapping[str, Path] | None = None) -> list[Object]:
    """The file's meshes as scene ``Object``s, one per (mesh, material) pair, with vertex
    normals split by smoothing groups.  ``textures`` maps a material name to its loaded
    image (a mesh without uvs drops its texture).  Names are the mesh name, or
    ``mesh:material`` when a mesh has several materials; repeats get ``#2``..."""
    textures = textures or {}
    texture_files = texture_files or {}
    default = Material()
    parts: list[tuple[TdsMesh, np.ndarray, np.ndarray, Material, bool, str]] = []
    for mesh in tds.meshes:
        fm = np.full(len(mesh.faces), -1)
        names: list[str] = []
        for gname, idx, _ in mesh.groups:
            if gname not in names:
                names.append(gname)
            fm[idx] = names.index(gname)
        corner_n = smoothing_normals(mesh.vertices, mesh.faces, mesh.smoothing)
        used = [k for k in [*range(len(names)), -1] if (fm == k).any()]
        for k in used:
            sel = fm == k
            if k < 0:
                mat, two, label = default, False, "default"
            else:
                tm = tds.materials[names[k]]
                tex = textures.get(tm.name) if mesh.uvs is not None else None
                mat = material_from_tds(tm, tex, texture_files.get(tm.name) if tex is not None
                                        else None)
                two, label = tm.two_sided, tm.name
            parts.append((mesh, corner_n, sel, mat, two, label))
    counts: dict[int, int] = {}
    for mesh, *_ in parts:
        counts[id(mesh)] = counts.get(id(mesh), 0) + 1
    raw = [(m.name or "unnamed") if counts[id(m)] == 1 else f"{m.name or 'unnamed'}:{label}"
           for m, _, _, _, _, label in parts]
    objects = []
    for (mesh, corner_n, sel, mat, two, _), name in zip(parts, unique_names(raw),
                                                         strict=True):
        pos, tri, nrm, uv = _split_corners(mesh.vertices, mesh.faces[sel], corner_n[sel],
                                           mesh.uvs)
        try:
            objects.append(Object(name, pos, tri, nrm, uv, mat, two))
        except SceneError as e:
            raise SceneError(e.detail, path=tds.path or "<bytes>", chunk=NAMED_OBJECT,
                             offset=mesh.offset) from None
    return objects


def camera_frame(position: np.ndarray, target: np.ndarray, roll: float) -> np.ndarray:
    """The up vector of a 3DS camera: world z made perpendicular to the view direction
    (world y when looking along z), turned by ``roll`` degrees right-handed about the
    direction of view (the convention the exporter writes)."""
    d = np.asarray(target, np.float64) - np.asarray(position, np.float64)
    d /= np.linalg.norm(d)
    ref = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.999 else np.array([0.0, 1.0, 0.0])
    up = ref - (ref @ d) * d
    up /= np.linalg.norm(up)
    a = math.radians(roll)
    # Rodrigues about d (up is perpendicular to d).
    return up * math.cos(a) + np.cross(d, up) * math.sin(a)


def lens_to_fov_x(lens: float) -> float:
    """Horizontal field of view (degrees) of a ``lens`` mm lens on 36 mm wide film
    (3D Studio's convention: 43.456 mm is 45 degrees)."""
    return math.degrees(2 * math.atan(18.0 / lens))


def fov_x_to_lens(fov_x: float) -> float:
    """The inverse of ``lens_to_fov_x``."""
    return 18.0 / math.tan(math.radians(fov_x) / 2)
