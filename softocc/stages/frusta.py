"""Frustum geometry shared by the stages: look-at bases with a robust up vector,
projections, fitting a frustum around points, and box-versus-frustum tests.

All matrices follow GL conventions (the eye looks down -z; clip = P @ V @ world).
Arrays broadcast over a leading batch axis so that thousands of per-vertex frusta are
built and tested in a few numpy calls.
"""

from __future__ import annotations

import numba as nb
import numpy as np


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


def perspective(half_tan: np.ndarray, near: np.ndarray, far: np.ndarray,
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


@nb.njit(cache=True, parallel=True, error_model="numpy")
def _fit_frusta(eyes: np.ndarray, targets: np.ndarray, corners: np.ndarray, near: np.ndarray,
                max_half_tan: float, mvp: np.ndarray, half_tan: np.ndarray,
                clamped: np.ndarray) -> None:
    for j in nb.prange(eyes.shape[0]):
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


def box_corners(bounds: np.ndarray) -> np.ndarray:
    """The 8 corners (..., 8, 3) of axis-aligned boxes ``bounds`` (..., 2, 3) = (min, max)."""
    b = np.asarray(bounds, dtype=np.float64)
    idx = np.array([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)])
    return np.stack([b[..., idx[:, a], a] for a in range(3)], axis=-1)


def boxes_in_frusta(mvps: np.ndarray, bounds: np.ndarray,
                    planes: np.ndarray | None = None) -> np.ndarray:
    """(J, K) bool: whether box k (``bounds`` (K, 2, 3)) may intersect frustum j (``mvps``
    (J, 4, 4)).  Conservative: False only when the whole box lies outside one clip plane
    (the plane test of the box's nearest corner, in compiled code: thousands of frusta
    against hundreds of clusters).  ``planes`` (J, 4) adds one world plane per frustum,
    a x + b y + c z + d >= 0 kept (0, 0, 0, 1 keeps everything)."""
    mvps = np.ascontiguousarray(mvps, dtype=np.float64)
    b = np.asarray(bounds, dtype=np.float64).reshape(-1, 2, 3)
    centre = np.ascontiguousarray((b[:, 0] + b[:, 1]) / 2)
    half = np.ascontiguousarray((b[:, 1] - b[:, 0]) / 2)
    if planes is None:
        planes = np.zeros((len(mvps), 4))
        planes[:, 3] = 1.0
    out = np.empty((len(mvps), len(b)), dtype=np.bool_)
    _boxes_in_frusta(mvps, np.ascontiguousarray(planes, dtype=np.float64), centre, half, out)
    return out


@nb.njit(cache=True, parallel=True, error_model="numpy")
def _boxes_in_frusta(mvps: np.ndarray, planes: np.ndarray, centre: np.ndarray,
                     half: np.ndarray, out: np.ndarray) -> None:
    for j in nb.prange(mvps.shape[0]):
        m = mvps[j]
        for k in range(centre.shape[0]):
            inside = True
            # The six clip planes are row 3 +- rows 0, 1, 2 of the matrix; the 7th is
            # the job's own world plane.
            for p in range(7):
                if p < 6:
                    sign = 1.0 if p % 2 == 0 else -1.0
                    r = p // 2
                    d = m[3, 3] + sign * m[r, 3]
                else:
                    d = planes[j, 3]
                e = 0.0
                for a in range(3):
                    n = m[3, a] + sign * m[r, a] if p < 6 else planes[j, a]
                    d += n * centre[k, a]
                    e += abs(n) * half[k, a]
                if d + e < 0.0:
                    inside = False
                    break
            out[j, k] = inside
