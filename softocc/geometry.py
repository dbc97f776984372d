"""Geometry shared by every layer above the kernels: view and projection matrices (GL
conventions), frusta fitted around points and boxes tested against them, the hemicube's
camera axes and per-pixel form factors, affine transforms, and small mesh measures
(cross products, areas, normals, closedness, volume).

All matrices follow GL conventions (the eye looks down -z; clip = P @ V @ world).
Arrays broadcast over a leading batch axis so that thousands of per-vertex frusta are
built and tested in a few numpy calls; the loops over thousands of jobs are compiled.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numba as nb
import numpy as np

if TYPE_CHECKING:  # annotations only: no import at run time
    from .scene import Camera

# ---------------------------------------------------------------------------------------
# Views and projections.


def _normalize(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)

def robust_up(forward: np.ndarray) -> np.ndarray:
    """An up vector orthogonal to each unit ``forward`` (..., 3): the world axis least
    aligned with it, made orthogonal.  Never degenerate (the seed's cross product of the
    light position and normal vanishes when the two are parallel)."""
    f = np.asarray(forward, dtype=np.float64)
    axis = np.zeros_like(f)
    k = np.argmin(np.abs(f), axis=-1)
    np.put_along_axis(axis, k[..., None], 1.0, axis=-1)
    side = _normalize(np.cross(f, axis))
    return np.cross(side, f)

def look_at(eye: np.ndarray, forward: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
    """View matrices (..., 4, 4) for eyes (..., 3) looking along unit ``forward``; ``up``
    defaults to ``robust_up(forward)`` (it need only not be parallel to ``forward``)."""
    eye = np.asarray(eye, dtype=np.float64)
    f = _normalize(np.asarray(forward, dtype=np.float64))
    u = robust_up(f) if up is None else np.asarray(up, dtype=np.float64)
    s = _normalize(np.cross(f, u))
    u = np.cross(s, f)
    shape = np.broadcast_shapes(eye.shape, f.shape)[:-1]
    view = np.zeros(shape + (4, 4))
    view[..., 0, :3] = s
    view[..., 1, :3] = u
    view[..., 2, :3] = -f
    view[..., :3, 3] = -np.einsum("...ij,...j->...i", view[..., :3, :3], eye)
    view[..., 3, 3] = 1.0
    return view

def perspective(half_tan: np.ndarray | float, near: np.ndarray | float,
                far: np.ndarray | float,
                aspect: float = 1.0) -> np.ndarray:
    """Symmetric GL projections (..., 4, 4): ``half_tan`` = tan(fov_y / 2), x scaled by
    ``aspect`` = width / height; ``near`` < ``far`` distances along the view axis."""
    t = np.asarray(half_tan, dtype=np.float64)
    n = np.asarray(near, dtype=np.float64)
    f = np.asarray(far, dtype=np.float64)
    shape = np.broadcast_shapes(t.shape, n.shape, f.shape)
    p = np.zeros(shape + (4, 4))
    p[..., 0, 0] = 1.0 / (t * aspect)
    p[..., 1, 1] = 1.0 / t
    p[..., 2, 2] = (f + n) / (n - f)
    p[..., 2, 3] = 2.0 * f * n / (n - f)
    p[..., 3, 2] = -1.0
    return p

def fov_from_width(width: np.ndarray, distance: np.ndarray) -> np.ndarray:
    """Full field of view (radians) that spans ``width`` at ``distance``: 2 atan(w / 2d).
    (The seed writes tan(Fw / 2) * 2 * D, which is not an angle.)"""
    return 2.0 * np.arctan(np.asarray(width) / (2.0 * np.asarray(distance)))

def camera_matrix(camera: Camera) -> np.ndarray:
    """The camera's view-projection (4, 4) float64 (GL conventions, aspect from size):
    ``camera.projection_matrix() @ camera.view_matrix()``."""
    return camera.projection_matrix() @ camera.view_matrix()


# ---------------------------------------------------------------------------------------
# Frusta: fitted around boxes, boxes tested against them.


def fit_frusta(eyes: np.ndarray, targets: np.ndarray, corners: np.ndarray,
               near: np.ndarray, max_half_tan: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frusta from ``eyes`` (J, 3) towards ``targets`` (J, 3), fitted around the bounding
    boxes given by their ``corners`` (J, 8, 3): near plane at ``near`` (J,), far plane at
    twice the farthest corner's depth.  Returns (mvp (J, 4, 4) float64, half_tan (J,), clamped
    (J,) bool) where ``clamped`` marks frusta that could not contain the whole box (a corner
    at or behind the near plane, or wider than ``max_half_tan``).  The view is
    ``look_at(eye, normalize(target - eye))`` and the projection ``perspective(half_tan,
    near, far)``, computed per job in compiled code (thousands of jobs per scene)."""
    J = len(eyes)
    mvp = np.empty((J, 4, 4))
    half_tan = np.empty(J)
    clamped = np.empty(J, dtype=np.bool_)
    _fit_frusta(np.ascontiguousarray(eyes, dtype=np.float64),
                np.ascontiguousarray(targets, dtype=np.float64),
                np.ascontiguousarray(corners, dtype=np.float64),
                np.ascontiguousarray(np.broadcast_to(near, (J,)), dtype=np.float64),
                float(max_half_tan), mvp, half_tan, clamped)
    return mvp, half_tan, clamped

@nb.njit(cache=True, error_model="numpy")
def _unit(x: float, y: float, z: float) -> tuple:
    n = np.sqrt(x * x + y * y + z * z)
    if n > 0:
        return x / n, y / n, z / n
    return x, y, z

# Below this much work (frusta, box tests, light triangles x points) a kernel runs on one
# thread: a parallel region costs tens of microseconds to start on an idle machine and
# milliseconds on a busy one, more than the work.  Results are the same bits either way
# (every output element is computed alone).
PARALLEL_MIN_FRUSTA = 16384
PARALLEL_MIN_BOX_TESTS = 1 << 18

@nb.njit(cache=True, parallel=True, error_model="numpy")
def _fit_frusta(eyes: np.ndarray, targets: np.ndarray, corners: np.ndarray, near: np.ndarray,
                max_half_tan: float, mvp: np.ndarray, half_tan: np.ndarray,
                clamped: np.ndarray) -> None:
    if eyes.shape[0] < PARALLEL_MIN_FRUSTA:
        for j in range(eyes.shape[0]):
            _fit_one(j, eyes, targets, corners, near, max_half_tan, mvp, half_tan, clamped)
    else:
        for j in nb.prange(eyes.shape[0]):
            _fit_one(j, eyes, targets, corners, near, max_half_tan, mvp, half_tan, clamped)

@nb.njit(cache=True, inline="always", error_model="numpy")
def _fit_one(j: int, eyes: np.ndarray, targets: np.ndarray, corners: np.ndarray,
             near: np.ndarray, max_half_tan: float, mvp: np.ndarray, half_tan: np.ndarray,
             clamped: np.ndarray) -> None:
    ex, ey, ez = eyes[j, 0], eyes[j, 1], eyes[j, 2]
    fx, fy, fz = _unit(targets[j, 0] - ex, targets[j, 1] - ey, targets[j, 2] - ez)
    # robust_up: the world axis least aligned with f (first of ties), made orthogonal
    ax, ay, az = abs(fx), abs(fy), abs(fz)
    k = 0 if ax <= ay and ax <= az else (1 if ay <= az else 2)
    a0, a1, a2 = (1.0, 0.0, 0.0) if k == 0 else ((0.0, 1.0, 0.0) if k == 1
                                                else (0.0, 0.0, 1.0))
    sx, sy, sz = _unit(fy * a2 - fz * a1, fz * a0 - fx * a2, fx * a1 - fy * a0)
    ux, uy, uz = sy * fz - sz * fy, sz * fx - sx * fz, sx * fy - sy * fx
    # look_at: s = normalize(f x u), u = s x f; rows s, u, -f
    sx, sy, sz = _unit(fy * uz - fz * uy, fz * ux - fx * uz, fx * uy - fy * ux)
    ux, uy, uz = sy * fz - sz * fy, sz * fx - sx * fz, sx * fy - sy * fx
    tx = -(sx * ex + sy * ey + sz * ez)
    ty = -(ux * ex + uy * ey + uz * ez)
    tz = fx * ex + fy * ey + fz * ez
    n = near[j]
    spread = 0.0
    ok = True
    far = -np.inf
    for c in range(corners.shape[1]):
        px, py, pz = corners[j, c, 0], corners[j, c, 1], corners[j, c, 2]
        lx = sx * px + sy * py + sz * pz + tx
        ly = ux * px + uy * py + uz * pz + ty
        d = -(-fx * px - fy * py - fz * pz + tz)
        far = max(far, d)
        if d > n * 1.0001:
            spread = max(spread, max(abs(lx), abs(ly)) / d)
        else:
            ok = False
    t = spread * (1.0 + 1e-3) + 1e-9
    cl = (not ok) or t > max_half_tan
    if cl:
        t = max_half_tan
    # The far plane well behind the light: depth just in front of it is then resolved
    # finely in float32 (a far plane at the light squeezes its depths against 1.0).
    f = far * 2.0 + n
    half_tan[j] = t
    clamped[j] = cl
    p00 = 1.0 / t
    p22 = (f + n) / (n - f)
    p23 = 2.0 * f * n / (n - f)
    m = mvp[j]
    m[0, 0], m[0, 1], m[0, 2], m[0, 3] = p00 * sx, p00 * sy, p00 * sz, p00 * tx
    m[1, 0], m[1, 1], m[1, 2], m[1, 3] = p00 * ux, p00 * uy, p00 * uz, p00 * ty
    m[2, 0], m[2, 1], m[2, 2], m[2, 3] = -p22 * fx, -p22 * fy, -p22 * fz, p22 * tz + p23
    m[3, 0], m[3, 1], m[3, 2], m[3, 3] = fx, fy, fz, -tz

def box_corners(bounds: np.ndarray) -> np.ndarray:
    """The 8 corners (..., 8, 3) of axis-aligned boxes ``bounds`` (..., 2, 3) = (min, max)."""
    b = np.asarray(bounds, dtype=np.float64)
    idx = np.array([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)])
    return np.stack([b[..., idx[:, a], a] for a in range(3)], axis=-1)

def boxes_in_frusta(mvps: np.ndarray, bounds: np.ndarray,
                    planes: np.ndarray | None = None, tree: tuple | None = None,
                    by_box: bool = False) -> np.ndarray:
    """(J, K) bool: whether box k (``bounds`` (K, 2, 3)) may intersect frustum j (``mvps``
    (J, 4, 4)).  Conservative: False only when the whole box lies outside one clip plane
    (the plane test of the box's nearest corner, in compiled code: thousands of frusta
    against hundreds of clusters).  ``planes`` (J, 4) adds one world plane per frustum,
    a x + b y + c z + d >= 0 kept (0, 0, 0, 1 keeps everything).  ``tree``: the boxes'
    ``box_tree``: each frustum then tests only the boxes of the nodes it meets (log K
    node tests where it sees a few of K boxes instead of K), with the same result: a node
    is skipped only when it lies outside a plane by more than rounding, so every box in
    it is outside by the exact test too.  ``by_box``: the result transposed, (K, J) (each
    box's frusta contiguous), made so directly (with ``tree`` only)."""
    mvps = np.ascontiguousarray(mvps, dtype=np.float64)
    b = np.asarray(bounds, dtype=np.float64).reshape(-1, 2, 3)
    centre = np.ascontiguousarray((b[:, 0] + b[:, 1]) / 2)
    half = np.ascontiguousarray((b[:, 1] - b[:, 0]) / 2)
    if planes is None:
        planes = np.zeros((len(mvps), 4))
        planes[:, 3] = 1.0
    planes = np.ascontiguousarray(planes, dtype=np.float64)
    if tree is None or len(b) == 0:
        out = np.empty((len(mvps), len(b)), dtype=np.bool_)
        _boxes_in_frusta(mvps, planes, centre, half, out)
        return out.T.copy() if by_box else out
    out = np.zeros((len(b), len(mvps)) if by_box else (len(mvps), len(b)), dtype=np.bool_)
    node_centre, node_half, child, start, end, order = tree
    _boxes_in_frusta_tree(mvps, planes, centre, half, node_centre, node_half, child,
                          start, end, order, by_box, out)
    return out

@nb.njit(cache=True, parallel=True, error_model="numpy")
def _boxes_in_frusta(mvps: np.ndarray, planes: np.ndarray, centre: np.ndarray,
                     half: np.ndarray, out: np.ndarray) -> None:
    if mvps.shape[0] * centre.shape[0] < PARALLEL_MIN_BOX_TESTS:
        for j in range(mvps.shape[0]):
            _boxes_of(j, mvps, planes, centre, half, out)
    else:
        for j in nb.prange(mvps.shape[0]):
            _boxes_of(j, mvps, planes, centre, half, out)

@nb.njit(cache=True, inline="always", error_model="numpy")
def _boxes_of(j: int, mvps: np.ndarray, planes: np.ndarray, centre: np.ndarray,
              half: np.ndarray, out: np.ndarray) -> None:
    for k in range(centre.shape[0]):
        out[j, k] = not _box_outside(mvps[j], planes[j], centre[k], half[k], 0.0)

@nb.njit(cache=True, inline="always", error_model="numpy")
def _box_outside(m: np.ndarray, plane: np.ndarray, centre: np.ndarray, half: np.ndarray,
                 margin: float) -> bool:
    """Whether the box (``centre``, ``half`` (3,)) lies wholly outside one of the six clip
    planes of ``m`` (4, 4) or the world ``plane`` (4,).  ``margin`` > 0: only when it lies
    outside by more than ``margin`` x the plane's terms' magnitudes (a node of a box
    hierarchy is then outside by more than any rounding of a box inside it)."""
    # The six clip planes are row 3 +- rows 0, 1, 2 of the matrix; the 7th is the job's
    # own world plane.
    for p in range(7):
        if p < 6:
            sign = 1.0 if p % 2 == 0 else -1.0
            r = p // 2
            d = m[3, 3] + sign * m[r, 3]
        else:
            d = plane[3]
        size = abs(d)
        e = 0.0
        for a in range(3):
            n = m[3, a] + sign * m[r, a] if p < 6 else plane[a]
            d += n * centre[a]
            e += abs(n) * half[a]
            size += abs(n) * (abs(centre[a]) + half[a])
        # margin 0: the exact test, d + e < 0, whatever the magnitudes (an infinite box).
        if d + e < (-margin * size if margin > 0.0 else 0.0):
            return True
    return False

def box_tree(bounds: np.ndarray, leaf: int = 4) -> tuple[np.ndarray, ...]:
    """A bounding-box hierarchy over boxes ``bounds`` (K, 2, 3) for ``boxes_in_frusta``:
    median splits of the box centres along the longest axis, down to ``leaf`` boxes.
    Returns (node centre (N, 3), node half size (N, 3), first child (N,) int64 (-1 at a
    leaf), start and end (N,) int64 of each node's range in ``order``, order (K,) int64:
    box indices).  A node's box is exactly the union of its boxes' (min and max)."""
    b = np.asarray(bounds, dtype=np.float64).reshape(-1, 2, 3)
    K = len(b)
    cap = max(1, 2 * K)
    lo, hi = np.empty((cap, 3)), np.empty((cap, 3))
    child = np.full(cap, -1, dtype=np.int64)
    start, end = np.zeros(cap, np.int64), np.zeros(cap, np.int64)
    order = np.arange(K, dtype=np.int64)
    n = _box_tree(np.ascontiguousarray(b), int(leaf), lo, hi, child, start, end, order)
    return ((lo[:n] + hi[:n]) / 2, (hi[:n] - lo[:n]) / 2, child[:n], start[:n], end[:n],
            order)

@nb.njit(cache=True, error_model="numpy")
def _box_tree(b: np.ndarray, leaf: int, lo: np.ndarray, hi: np.ndarray, child: np.ndarray,
              start: np.ndarray, end: np.ndarray, order: np.ndarray) -> int:
    K = b.shape[0]
    if K == 0:
        return 0
    start[0], end[0] = 0, K
    n = 1
    stack = [0]
    while len(stack):
        node = stack.pop()
        s, e = start[node], end[node]
        for a in range(3):
            lo[node, a] = np.inf
            hi[node, a] = -np.inf
        for i in range(s, e):
            k = order[i]
            for a in range(3):
                lo[node, a] = min(lo[node, a], b[k, 0, a])
                hi[node, a] = max(hi[node, a], b[k, 1, a])
        if e - s <= leaf:
            continue
        c = np.empty(e - s)
        axis, spread = 0, -1.0
        for a in range(3):
            cmin, cmax = np.inf, -np.inf
            for i in range(s, e):
                x = b[order[i], 0, a] + b[order[i], 1, a]
                cmin, cmax = min(cmin, x), max(cmax, x)
            if cmax - cmin > spread:
                axis, spread = a, cmax - cmin
        for i in range(s, e):
            c[i - s] = b[order[i], 0, axis] + b[order[i], 1, axis]
        sorted_ = order[s:e][np.argsort(c, kind="mergesort")]
        order[s:e] = sorted_
        mid = s + (e - s) // 2
        child[node] = n
        start[n], end[n], start[n + 1], end[n + 1] = s, mid, mid, e
        stack.append(n + 1)
        stack.append(n)
        n += 2
    return n

@nb.njit(cache=True, parallel=True, error_model="numpy")
def _boxes_in_frusta_tree(mvps: np.ndarray, planes: np.ndarray, centre: np.ndarray,
                          half: np.ndarray, node_centre: np.ndarray, node_half: np.ndarray,
                          child: np.ndarray, start: np.ndarray, end: np.ndarray,
                          order: np.ndarray, by_box: bool, out: np.ndarray) -> None:
    # A frustum meets a few nodes per level: about 8 log2(K) box tests each.
    work = mvps.shape[0] * 8 * (1 + int(np.log2(max(1, centre.shape[0]))))
    if work < PARALLEL_MIN_BOX_TESTS:
        for j in range(mvps.shape[0]):
            _tree_of(j, mvps, planes, centre, half, node_centre, node_half, child, start,
                     end, order, by_box, out)
    else:
        for j in nb.prange(mvps.shape[0]):
            _tree_of(j, mvps, planes, centre, half, node_centre, node_half, child, start,
                     end, order, by_box, out)

@nb.njit(cache=True, inline="always", error_model="numpy")
def _tree_of(j: int, mvps: np.ndarray, planes: np.ndarray, centre: np.ndarray,
             half: np.ndarray, node_centre: np.ndarray, node_half: np.ndarray,
             child: np.ndarray, start: np.ndarray, end: np.ndarray, order: np.ndarray,
             by_box: bool, out: np.ndarray) -> None:
    # out is all False on entry: only the boxes of the nodes met are written.
    stack = np.empty(64, dtype=np.int64)
    top = 1
    stack[0] = 0
    while top > 0:
        top -= 1
        node = stack[top]
        if _box_outside(mvps[j], planes[j], node_centre[node], node_half[node], 1e-9):
            continue
        c = child[node]
        if c < 0:
            for i in range(start[node], end[node]):
                k = order[i]
                inside = not _box_outside(mvps[j], planes[j], centre[k], half[k], 0.0)
                if by_box:
                    out[k, j] = inside
                else:
                    out[j, k] = inside
        else:
            stack[top] = c + 1
            stack[top + 1] = c
            top += 2

def clusters(positions: np.ndarray, triangles: np.ndarray,
             max_triangles: int = 1024) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Split a mesh into spatially coherent clusters of at most ``max_triangles`` by
    recursive median splits of the triangle centroids along the longest axis.  Returns a
    list of (positions (n, 3), triangles (m, 3) re-indexed, bounds (2, 3)), so that a
    frustum can skip whole clusters of a large mesh before any triangle setup."""
    positions = np.asarray(positions, dtype=np.float64)
    triangles = np.asarray(triangles)
    if len(triangles) <= max_triangles:  # one cluster: the mesh as it is
        return [(positions, triangles.astype(np.int32),
                 np.array([positions.min(axis=0), positions.max(axis=0)]))]
    centroids = positions[triangles].mean(axis=1)
    out = []
    stack = [np.arange(len(triangles))]
    while stack:
        idx = stack.pop()
        if len(idx) <= max_triangles:
            used, local = np.unique(triangles[idx], return_inverse=True)
            pos = positions[used]
            out.append((pos, local.reshape(-1, 3).astype(np.int32),
                        np.array([pos.min(axis=0), pos.max(axis=0)])))
            continue
        c = centroids[idx]
        axis = int(np.argmax(c.max(axis=0) - c.min(axis=0)))
        half = len(idx) // 2
        order = np.argpartition(c[:, axis], half)
        stack += [idx[order[half:]], idx[order[:half]]]
    return out

# ---------------------------------------------------------------------------------------
# The hemicube: its five cameras' axes and per-pixel form factors.


def cube_axes(normals: np.ndarray) -> np.ndarray:
    """(V, 5, 3) axes of the lq5 cameras: the normal, then +-t1, +-t2 of a tangent basis."""
    t2 = robust_up(normals)
    t1 = np.cross(t2, normals)
    return np.stack([normals, t1, -t1, t2, -t2], axis=1)

# The closed form of the form-factor weights, shared by the images below and the batch
# executor's in-kernel weights (softocc.raster.execute): one body, so the two give the
# same float32 bits.  Compiled without numba's runtime (no allocation) so that the
# kernels built without it can call them.
_FF_OPTIONS: dict[str, Any] = {"cache": True, "nogil": True, "error_model": "numpy", "_nrt": False}


@nb.njit(**_FF_OPTIONS)
def form_factor_params(m: np.ndarray, normal: np.ndarray, cone: np.ndarray) -> tuple:
    """The weights' constants of one frustum ``m`` (4, 4) float64 (``perspective() @
    look_at()``), unit world ``normal`` (3,) and spot ``cone`` (4,) (see
    form_factor_weights): (tan of the half field of view, the normal in view axes scaled
    for the image plane (x, y, z), the cone's axis likewise (x, y, z), the cone's cosine)."""
    # P @ V with P = diag(1/t, 1/t, ., .), row 3 = -(view z): recover the view basis.
    t = 1.0 / np.sqrt(m[1, 0] ** 2 + m[1, 1] ** 2 + m[1, 2] ** 2)
    nx = ny = nz = 0.0
    sx = sy = sz = 0.0
    for k in range(3):
        nx += t * m[0, k] * normal[k]
        ny += t * m[1, k] * normal[k]
        nz -= m[3, k] * normal[k]
        sx += t * m[0, k] * cone[k]
        sy += t * m[1, k] * cone[k]
        sz -= m[3, k] * cone[k]
    return t, nx, ny, nz, sx, sy, sz, cone[3]


@nb.njit(**_FF_OPTIONS)
def form_factor_rect(p: tuple, R: int, out: np.ndarray, us: np.ndarray, x0: int, y0: int,
                     x1: int, y1: int) -> None:
    """The form-factor weights of ``form_factor_params`` ``p`` on pixels x0..x1-1,
    y0..y1-1 of an R x R viewport, into ``out`` (H, W) float32 (rows bottom-up; other
    pixels untouched); ``us`` (at least R) float64 scratch."""
    t, nx, ny, nz, sx, sy, sz, cos_c = p
    da = (2.0 * t / R) ** 2
    for x in range(x0, x1):
        us[x] = t * (2.0 * (x + 0.5) / R - 1.0)
    for y in range(y0, y1):
        v = t * (2.0 * (y + 0.5) / R - 1.0)
        row = out[y]
        for x in range(x0, x1):
            u = us[x]
            r2 = 1.0 + u * u + v * v
            # direction (u, v, -1) in view space: cos * |d| = n . d
            row[x] = np.float32(max(0.0, nx * u + ny * v - nz) * da / (r2 * r2))
    if cos_c > -1.0:
        # A spot's point seen through a pixel emits towards the eye only when the way
        # back, -d, lies within its cone about the axis s.
        for y in range(y0, y1):
            v = t * (2.0 * (y + 0.5) / R - 1.0)
            row = out[y]
            for x in range(x0, x1):
                u = us[x]
                if -(sx * u + sy * v - sz) < cos_c * np.sqrt(1.0 + u * u + v * v):
                    row[x] = 0.0


@nb.njit(cache=True, parallel=True, error_model="numpy")
def _form_factor_weights(mvps: np.ndarray, normals: np.ndarray, cones: np.ndarray,
                         R: int) -> np.ndarray:
    J = mvps.shape[0]
    out = np.empty((J, R, R), dtype=np.float32)
    for j in nb.prange(J):
        us = np.empty(R)
        form_factor_rect(form_factor_params(mvps[j], normals[j], cones[j]), R, out[j], us,
                         0, 0, R, R)
    return out


def form_factor_table(mvps: np.ndarray, normals: np.ndarray,
                      cones: np.ndarray | None = None) -> np.ndarray:
    """(J, 8) float64 ``form_factor_params`` per job (``form_factor_weights``'
    arguments): what the batch executor computes the weights from, pixel by pixel."""
    J = len(mvps)
    if cones is None:
        cones = np.zeros((J, 4))
        cones[:, 3] = -2.0
    out = np.empty((J, 8))
    _form_factor_table(np.ascontiguousarray(mvps, dtype=np.float64),
                       np.ascontiguousarray(normals, dtype=np.float64),
                       np.ascontiguousarray(cones, dtype=np.float64), out)
    return out


@nb.njit(cache=True, error_model="numpy")
def _form_factor_table(mvps: np.ndarray, normals: np.ndarray, cones: np.ndarray,
                       out: np.ndarray) -> None:
    for j in range(mvps.shape[0]):
        p = form_factor_params(mvps[j], normals[j], cones[j])
        for k in range(8):
            out[j, k] = p[k]

def form_factor_weights(mvps: np.ndarray, normals: np.ndarray, R: int,
                        cones: np.ndarray | None = None) -> np.ndarray:
    """Per-pixel weights (J, R, R) float32, rows bottom-up, of the R x R viewports of the
    symmetric perspective frusta ``mvps`` (J, 4, 4) (``perspective() @ look_at()``): pixel
    solid angle times the cosine at the receiver of unit normal ``normals`` (J, 3) (world),
    clamped at 0 below the receiver's plane -- the hemicube's delta form factor times pi
    for this image plane, so a light of radiance L whose visible pixels sum to S gives
    irradiance L * S.  In steradians.  ``cones`` (J, 4): per job a spot's unit world
    emission axis and the cosine of its half-angle (``light_cones``; a cosine <= -1: no
    cone): a pixel whose direction, reversed, lies outside the cone weighs 0 (every point
    of the light emits only into its cone)."""
    if cones is None:
        cones = np.zeros((len(mvps), 4))
        cones[:, 3] = -2.0
    return _form_factor_weights(np.ascontiguousarray(mvps, dtype=np.float64),
                                np.ascontiguousarray(normals, dtype=np.float64),
                                np.ascontiguousarray(cones, dtype=np.float64), R)

# ---------------------------------------------------------------------------------------
# Affine transforms.


def rotation_xyz(degrees: np.ndarray) -> np.ndarray:
    """(3, 3) rotation by ``degrees`` (x, y, z) about the world x, then y, then z axes
    (R = Rz Ry Rx, right-handed, counter-clockwise looking down each axis)."""
    ax, ay, az = np.radians(degrees)
    cx, sx, cy, sy, cz, sz = (math.cos(ax), math.sin(ax), math.cos(ay), math.sin(ay),
                              math.cos(az), math.sin(az))
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx

def compose(translate: np.ndarray | None = None, rotate: np.ndarray | None = None,
            scale: np.ndarray | float | None = None) -> np.ndarray:
    """(4, 4) affine matrix applying ``scale`` (a number or per axis), then ``rotate``
    (degrees about x, y, z in that order), then ``translate``: p' = T R S p."""
    m = np.eye(4)
    if scale is not None:
        m[:3, :3] = np.diag(np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,)))
    if rotate is not None:
        m[:3, :3] = rotation_xyz(np.asarray(rotate, dtype=np.float64)) @ m[:3, :3]
    if translate is not None:
        m[:3, 3] = translate
    return m

# ---------------------------------------------------------------------------------------
# Mesh measures.


def triangle_cross(positions: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(M, 3) cross products (b - a) x (c - a): the face normal times twice the area."""
    p = positions[triangles]
    with np.errstate(over="ignore", invalid="ignore"):
        return np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])

def triangle_areas(positions: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(M,) triangle areas in square world units."""
    with np.errstate(over="ignore", invalid="ignore"):
        return 0.5 * np.linalg.norm(triangle_cross(positions, triangles), axis=1)

def normalize_rows(v: np.ndarray, fallback: Sequence[float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """Rows of ``v`` scaled to unit length; rows of (near) zero or non-finite length become
    ``fallback``."""
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        n = np.linalg.norm(v, axis=1, keepdims=True)
        out = v / n
    bad = ~(np.isfinite(out).all(axis=1) & (n[:, 0] > 1e-300))
    out[bad] = fallback
    return out

def area_weighted_normals(positions: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(N, 3) unit vertex normals: the sum of the cross products (face normal x 2 area) of
    the faces using each vertex, normalized.  A vertex no face of positive area uses gets
    (0, 0, 1)."""
    acc = np.zeros((len(positions), 3))
    cross = triangle_cross(positions, triangles)
    for k in range(3):
        np.add.at(acc, triangles[:, k], cross)
    return normalize_rows(acc)

def is_closed(positions: np.ndarray, triangles: np.ndarray) -> bool:
    """Whether the mesh is closed and consistently wound: after welding vertices at equal
    positions, every directed edge appears exactly once and its reverse exactly once."""
    _, weld = np.unique(positions, axis=0, return_inverse=True)
    t = weld.reshape(-1)[triangles]
    t = t[(t[:, 0] != t[:, 1]) & (t[:, 1] != t[:, 2]) & (t[:, 2] != t[:, 0])]
    if len(t) == 0:
        return False
    edges = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]).astype(np.int64)
    n = int(t.max()) + 1
    fwd = edges[:, 0] * n + edges[:, 1]
    rev = edges[:, 1] * n + edges[:, 0]
    u, counts = np.unique(fwd, return_counts=True)
    if (counts != 1).any():
        return False
    return bool(np.isin(rev, u, assume_unique=False).all())

def signed_volume(positions: np.ndarray, triangles: np.ndarray) -> float:
    """Signed enclosed volume (positive when a closed mesh's normals point outwards)."""
    p = positions[triangles]
    with np.errstate(over="ignore", invalid="ignore"):
        return float(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6.0)
