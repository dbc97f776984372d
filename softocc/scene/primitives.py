"""Procedural meshes and the affine transforms applied to scene geometry.

Every primitive is built in its own frame, centred on the origin (unless ``center`` says
otherwise), counter-clockwise from outside, with unit vertex normals:

========== ====================================================== ==========================
primitive  parameters (defaults)                                  vertices / triangles
========== ====================================================== ==========================
box        ``extents`` [1, 1, 1], ``center``                      24 / 12 (flat faces, uvs)
plane      ``size`` [1, 1], ``subdivisions`` 1 (or [nx, ny]),     (nx+1)(ny+1) / 2 nx ny
           ``center`` [0, 0, 0], ``normal`` [0, 0, 1], ``tangent`` (uvs)
quad       the same as plane (the name reads better for lights)
disk       ``radius`` 1, ``segments`` 32, ``center``, ``normal``,  segments+1 / segments
           ``tangent``                                            (uvs)
sphere     ``radius`` 1, ``subdivisions`` 2, ``center``            icosphere: 10 4^s + 2 /
                                                                  20 4^s (no uvs)
cylinder   ``radius`` 1, ``height`` 1, ``segments`` 32, ``center`` 4 s + 2 / 4 s (axis z,
                                                                  capped, no uvs)
terrain    ``size`` [40, 40], ``subdivisions`` 320 (or [nx, ny]),  (nx+1)(ny+1) / 2 nx ny
           ``height`` 2, ``seed`` 0, ``center``                   (uvs)
========== ====================================================== ==========================

A plane / quad / disk lies in the plane through ``center`` perpendicular to ``normal``;
its first size axis (u) runs along ``tangent`` (default: world x made perpendicular to
the normal, or world y when the normal is along x) and its second along normal x tangent.
``terrain`` is the procedural scale-test object: a heightfield grid over ``size`` in x/y
whose z is a sum of eight seeded sine waves scaled to peak-to-peak ``height``; 320 x 320
cells give 204,800 triangles.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..geometry import area_weighted_normals, normalize_rows
from .model import Material, Object, SceneError

# Guards against a typo building a mesh that exhausts memory.
MAX_TRIANGLES = 20_000_000


class Geometry(NamedTuple):
    """Plain mesh arrays: ``positions`` (N, 3) float64, ``triangles`` (M, 3) int32,
    ``normals`` (N, 3) unit, ``uvs`` (N, 2) or None."""

    positions: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray | None

    def to_object(self, name: str, material: Material | None = None,
                  two_sided: bool = False) -> Object:
        """The scene ``Object`` ``name`` of these arrays (validated), with ``material``
        (default: the default grey)."""
        return Object(name, self.positions, self.triangles, self.normals, self.uvs,
                      Material() if material is None else material, two_sided)


# ---------------------------------------------------------------------------------------
# Parameter checking (values arrive from TOML: numbers, lists, strings).


def _num(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _float(key: str, v: object, lo: float = 0.0, positive: bool = True) -> float:
    if not _num(v) or not math.isfinite(float(v)):  # type: ignore[arg-type]
        raise SceneError(f"expected a number, got {v!r}", key=key)
    f = float(v)  # type: ignore[arg-type]
    if positive and not f > lo:
        raise SceneError(f"must be > {lo:g}, got {v!r}", key=key)
    return f


def _int(key: str, v: object, lo: int, hi: int) -> int:
    if not isinstance(v, int) or isinstance(v, bool):
        raise SceneError(f"expected an integer, got {v!r}", key=key)
    if not lo <= v <= hi:
        raise SceneError(f"must be an integer in [{lo}, {hi}], got {v}", key=key)
    return v


def _vec(key: str, v: object, n: int, positive: bool = False) -> np.ndarray:
    if not isinstance(v, (list, tuple, np.ndarray)) or len(v) != n \
            or not all(_num(x) and math.isfinite(float(x)) for x in v):
        raise SceneError(f"expected {n} numbers, got {v!r}", key=key)
    a = np.array([float(x) for x in v])
    if positive and not (a > 0).all():
        raise SceneError(f"every component must be > 0, got {list(v)}", key=key)
    return a


def _int2(key: str, v: object, lo: int, hi: int) -> tuple[int, int]:
    if isinstance(v, (list, tuple)):
        if len(v) != 2:
            raise SceneError(f"expected an integer or two integers, got {v!r}", key=key)
        return _int(key, v[0], lo, hi), _int(key, v[1], lo, hi)
    n = _int(key, v, lo, hi)
    return n, n


def _direction(key: str, v: object) -> np.ndarray:
    a = _vec(key, v, 3)
    n = np.linalg.norm(a)
    if not n > 0:
        raise SceneError("must be a non-zero direction", key=key)
    return a / n


# ---------------------------------------------------------------------------------------
# Builders, each in its own frame.


def box(extents: np.ndarray) -> Geometry:
    """A box of ``extents`` (x, y, z) centred on the origin: 6 faces of 4 own vertices
    (flat normals), 12 triangles, uvs [0, 1]^2 on each face."""
    h = np.asarray(extents, dtype=np.float64) / 2
    pos, nrm, tri = [], [], []
    # (normal axis, sign): corners ordered counter-clockwise seen from outside.
    for axis in range(3):
        for sign in (1.0, -1.0):
            n = np.zeros(3)
            n[axis] = sign
            u_ax, v_ax = (axis + 1) % 3, (axis + 2) % 3
            u = np.zeros(3)
            v = np.zeros(3)
            u[u_ax], v[v_ax] = 1.0, 1.0
            if sign < 0:
                u, v = v, u  # keep u x v = n
            c = n * h
            base = len(pos)
            for su, sv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                pos.append(c + su * u * h + sv * v * h)
                nrm.append(n)
            tri += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
    uv = np.tile(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]), (6, 1))
    return Geometry(np.array(pos), np.array(tri, dtype=np.int32), np.array(nrm), uv)


def grid(size: np.ndarray, nx: int, ny: int) -> Geometry:
    """A flat grid in z = 0, ``size`` (x, y) centred on the origin, ``nx`` x ``ny`` cells,
    normal +z, uvs over [0, 1]^2.  Vertex (i, j) is index j (nx + 1) + i."""
    xs = np.linspace(-size[0] / 2, size[0] / 2, nx + 1)
    ys = np.linspace(-size[1] / 2, size[1] / 2, ny + 1)
    gx, gy = np.meshgrid(xs, ys)
    pos = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1)
    uv = np.stack([np.meshgrid(np.linspace(0, 1, nx + 1), np.linspace(0, 1, ny + 1))[k].ravel()
                   for k in range(2)], axis=1)
    i, j = np.meshgrid(np.arange(nx), np.arange(ny))
    a = (j * (nx + 1) + i).ravel()
    b, c, d = a + 1, a + nx + 2, a + nx + 1
    tri = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]).astype(np.int32)
    # Interleave the two halves of each cell so cells stay contiguous in the array.
    tri = tri.reshape(2, -1, 3).transpose(1, 0, 2).reshape(-1, 3)
    nrm = np.tile([0.0, 0.0, 1.0], (len(pos), 1))
    return Geometry(pos, tri, nrm, uv)


def disk(radius: float, segments: int) -> Geometry:
    """A disk of ``radius`` in z = 0 about the origin, a fan of ``segments`` triangles
    around a centre vertex (index 0), normal +z, planar uvs."""
    t = np.arange(segments) * (2 * math.pi / segments)
    ring = np.stack([np.cos(t), np.sin(t), np.zeros(segments)], axis=1) * radius
    pos = np.vstack([np.zeros((1, 3)), ring])
    k = np.arange(segments)
    tri = np.stack([np.zeros(segments, int), 1 + k, 1 + (k + 1) % segments], 1)
    uv = pos[:, :2] / (2 * radius) + 0.5
    return Geometry(pos, tri.astype(np.int32), np.tile([0.0, 0.0, 1.0], (len(pos), 1)), uv)


def icosphere(radius: float, subdivisions: int) -> Geometry:
    """An icosphere of ``radius`` about the origin: the icosahedron with each triangle
    split in four ``subdivisions`` times, projected onto the sphere; normals radial."""
    p = (1 + math.sqrt(5)) / 2
    v = [[-1, p, 0], [1, p, 0], [-1, -p, 0], [1, -p, 0], [0, -1, p], [0, 1, p],
         [0, -1, -p], [0, 1, -p], [p, 0, -1], [p, 0, 1], [-p, 0, -1], [-p, 0, 1]]
    f = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
         [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
         [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    verts = normalize_rows(np.array(v, dtype=np.float64))
    faces = np.array(f, dtype=np.int64)
    for _ in range(subdivisions):
        edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
        key = np.sort(edges, axis=1)
        uniq, inv = np.unique(key, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        mids = normalize_rows(verts[uniq[:, 0]] + verts[uniq[:, 1]])
        m = len(faces)
        a, b, c = faces[:, 0], faces[:, 1], faces[:, 2]
        ab, bc, ca = (len(verts) + inv[:m], len(verts) + inv[m:2 * m],
                      len(verts) + inv[2 * m:])
        verts = np.vstack([verts, mids])
        faces = np.concatenate([np.stack(x, 1) for x in
                                ((a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca))])
    return Geometry(verts * radius, faces.astype(np.int32), verts.copy(), None)


def cylinder(radius: float, height: float, segments: int) -> Geometry:
    """A capped cylinder about the z axis from z = -height/2 to height/2: a side band
    of 2 ``segments`` vertices with radial normals and two caps (own vertices, axial
    normals): 4 segments + 2 vertices, 4 segments triangles."""
    t = np.arange(segments) * (2 * math.pi / segments)
    ring = np.stack([np.cos(t), np.sin(t), np.zeros(segments)], axis=1)
    lo, hi = -height / 2, height / 2
    k = np.arange(segments)
    k1 = (k + 1) % segments
    side_pos = np.vstack([ring * radius + [0, 0, lo], ring * radius + [0, 0, hi]])
    side_nrm = np.vstack([ring, ring])
    side_tri = np.concatenate([np.stack([k, k1, segments + k1], 1),
                               np.stack([k, segments + k1, segments + k], 1)])
    o = 2 * segments
    top_pos = np.vstack([[0, 0, hi], ring * radius + [0, 0, hi]])
    top_tri = np.stack([np.full(segments, o), o + 1 + k, o + 1 + k1], 1)
    o2 = o + segments + 1
    bot_pos = np.vstack([[0, 0, lo], ring * radius + [0, 0, lo]])
    bot_tri = np.stack([np.full(segments, o2), o2 + 1 + k1, o2 + 1 + k], 1)
    pos = np.vstack([side_pos, top_pos, bot_pos])
    nrm = np.vstack([side_nrm, np.tile([0.0, 0, 1], (segments + 1, 1)),
                     np.tile([0.0, 0, -1], (segments + 1, 1))])
    tri = np.concatenate([side_tri, top_tri, bot_tri]).astype(np.int32)
    return Geometry(pos, tri, nrm, None)


def terrain(size: np.ndarray, nx: int, ny: int, height: float, seed: int) -> Geometry:
    """A heightfield over a ``size`` grid of ``nx`` x ``ny`` cells: z is a sum of eight
    sine waves with seeded directions, wavelengths (size/8 .. size/1.5) and phases, scaled
    to peak-to-peak ``height``; area-weighted normals."""
    g = grid(size, nx, ny)
    rng = np.random.default_rng(seed)
    xy = g.positions[:, :2]
    z = np.zeros(len(xy))
    extent = float(max(size))
    for _ in range(8):
        ang = rng.uniform(0, 2 * math.pi)
        wavelength = extent / rng.uniform(1.5, 8.0)
        phase = rng.uniform(0, 2 * math.pi)
        d = np.array([math.cos(ang), math.sin(ang)])
        z += math.sqrt(wavelength / extent) * np.sin(2 * math.pi * (xy @ d) / wavelength + phase)
    span = z.max() - z.min()
    z = (z - z.min()) / span * height if span > 0 else z * 0
    pos = g.positions.copy()
    pos[:, 2] = z - height / 2
    return Geometry(pos, g.triangles, area_weighted_normals(pos, g.triangles), g.uvs)


# ---------------------------------------------------------------------------------------
# Placement and transforms.


def frame(normal: np.ndarray, tangent: np.ndarray | None = None) -> np.ndarray:
    """(3, 3) rotation whose columns are (t, normal x t, normal): maps +z to ``normal`` and
    +x to ``tangent`` made perpendicular to it (default: world x, or world y when the
    normal is within ~25 degrees of x)."""
    n = normal / np.linalg.norm(normal)
    if tangent is None:
        tangent = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0.0, 1, 0])
    t = tangent - (tangent @ n) * n
    if not np.linalg.norm(t) > 1e-9 * np.linalg.norm(tangent):
        raise SceneError("tangent is parallel to the normal", key="tangent")
    t /= np.linalg.norm(t)
    return np.stack([t, np.cross(n, t), n], axis=1)


def apply_transform(g: Geometry, m: np.ndarray) -> Geometry:
    """``g`` moved by the affine (4, 4) ``m`` (column vectors: p' = m @ [p, 1]).  Normals
    use the inverse transpose and stay unit; a mirroring ``m`` (negative determinant)
    reverses the winding so the triangles still face along their normals.  A singular or
    non-affine ``m`` raises SceneError."""
    m = np.asarray(m, dtype=np.float64)
    if m.shape != (4, 4) or not np.isfinite(m).all():
        raise SceneError(f"transform must be a finite 4x4 matrix, got shape {m.shape}")
    if not np.array_equal(m[3], [0.0, 0.0, 0.0, 1.0]):
        raise SceneError(f"transform must be affine (last row 0 0 0 1), got {m[3].tolist()}")
    lin = m[:3, :3]
    det = float(np.linalg.det(lin))
    # Relative to the matrix's own scale, so a uniform scale by 1e-6 is still fine.
    if not abs(det) > 1e-12 * float(np.abs(lin).max()) ** 3:
        raise SceneError(f"transform is singular (determinant {det:g}): it flattens the mesh")
    pos = g.positions @ lin.T + m[:3, 3]
    nrm = normalize_rows(g.normals @ np.linalg.inv(lin))
    tri = g.triangles[:, ::-1].copy() if det < 0 else g.triangles
    return Geometry(pos, np.ascontiguousarray(tri), nrm, g.uvs)


def place(g: Geometry, center: np.ndarray | None = None, rotation: np.ndarray | None = None,
          ) -> Geometry:
    """``g`` rotated by the (3, 3) ``rotation`` and then moved to ``center``."""
    m = np.eye(4)
    if rotation is not None:
        m[:3, :3] = rotation
    if center is not None:
        m[:3, 3] = center
    return apply_transform(g, m)


# ---------------------------------------------------------------------------------------
# The registry: name -> parameters and builder.


@dataclass(frozen=True)
class Primitive:
    """A named procedural mesh: ``params`` maps each parameter to its default;
    ``build(params)`` gets every parameter, defaults filled in, already type-checked."""

    name: str
    params: dict[str, object]
    build: Callable[[dict[str, object]], Geometry]


def _oriented(g: Geometry, p: dict[str, object]) -> Geometry:
    normal = _direction("normal", p["normal"])
    tangent = None if p["tangent"] is None else _vec("tangent", p["tangent"], 3)
    return place(g, _vec("center", p["center"], 3), frame(normal, tangent))


def _check_count(key: str, tris: int) -> None:
    if tris > MAX_TRIANGLES:
        raise SceneError(f"would make {tris} triangles, more than the limit of "
                         f"{MAX_TRIANGLES}", key=key)


def _build_plane(p: dict[str, object]) -> Geometry:
    nx, ny = _int2("subdivisions", p["subdivisions"], 1, 16384)
    _check_count("subdivisions", 2 * nx * ny)
    return _oriented(grid(_vec("size", p["size"], 2, positive=True), nx, ny), p)


def _build_disk(p: dict[str, object]) -> Geometry:
    return _oriented(disk(_float("radius", p["radius"]),
                          _int("segments", p["segments"], 3, 65536)), p)


def _build_box(p: dict[str, object]) -> Geometry:
    return place(box(_vec("extents", p["extents"], 3, positive=True)),
                 _vec("center", p["center"], 3))


def _build_sphere(p: dict[str, object]) -> Geometry:
    return place(icosphere(_float("radius", p["radius"]),
                           _int("subdivisions", p["subdivisions"], 0, 8)),
                 _vec("center", p["center"], 3))


def _build_cylinder(p: dict[str, object]) -> Geometry:
    return place(cylinder(_float("radius", p["radius"]), _float("height", p["height"]),
                          _int("segments", p["segments"], 3, 65536)),
                 _vec("center", p["center"], 3))


def _build_terrain(p: dict[str, object]) -> Geometry:
    nx, ny = _int2("subdivisions", p["subdivisions"], 1, 16384)
    _check_count("subdivisions", 2 * nx * ny)
    seed = _int("seed", p["seed"], 0, 2**63 - 1)
    g = terrain(_vec("size", p["size"], 2, positive=True), nx, ny,
                _float("height", p["height"], positive=False), seed)
    return place(g, _vec("center", p["center"], 3))


_PLANE = {"size": [1.0, 1.0], "subdivisions": 1, "center": [0.0, 0.0, 0.0],
          "normal": [0.0, 0.0, 1.0], "tangent": None}
_ORIGIN = [0.0, 0.0, 0.0]

PRIMITIVES: dict[str, Primitive] = {
    p.name: p for p in (
        Primitive("box", {"extents": [1.0, 1.0, 1.0], "center": _ORIGIN}, _build_box),
        Primitive("plane", dict(_PLANE), _build_plane),
        Primitive("quad", dict(_PLANE), _build_plane),
        Primitive("disk", {"radius": 1.0, "segments": 32, "center": _ORIGIN,
                           "normal": [0.0, 0.0, 1.0], "tangent": None}, _build_disk),
        Primitive("sphere", {"radius": 1.0, "subdivisions": 2, "center": _ORIGIN},
                  _build_sphere),
        Primitive("cylinder", {"radius": 1.0, "height": 1.0, "segments": 32,
                               "center": _ORIGIN}, _build_cylinder),
        Primitive("terrain", {"size": [40.0, 40.0], "subdivisions": 320, "height": 2.0,
                              "seed": 0, "center": _ORIGIN}, _build_terrain),
    )
}


def build(name: str, **params: object) -> Geometry:
    """The primitive ``name`` (see the module table) with ``params``; SceneError names an
    unknown primitive or parameter, or the parameter whose value is wrong (``key``)."""
    prim = PRIMITIVES.get(name) if isinstance(name, str) else None
    if prim is None:
        raise SceneError(f"unknown primitive {name!r}; expected one of {sorted(PRIMITIVES)}",
                         key="primitive")
    for k in params:
        if k not in prim.params:
            raise SceneError(f"unknown key for primitive {name!r}; its parameters are "
                             f"{sorted(prim.params)}", key=k)
    full = {**prim.params, **params}
    return prim.build(full)
