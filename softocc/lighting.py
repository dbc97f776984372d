"""Analytic light transport: the unshadowed irradiance of polygonal lights, and tone mapping.

Irradiance from a uniformly emitting Lambertian polygon of radiance L at a point x with
unit normal n is Lambert's formula,  E = (L / 2) * sum_i theta_i (n . gamma_i),  over the
polygon's edges after clipping it to the point's upper hemisphere, where theta_i is the
angle the edge subtends at x and gamma_i the unit normal of the plane through x and the
edge.  Lights are triangle meshes; a triangle emits from its front side (its winding's
normal), from both sides for two-sided lights.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _edge_term(a: np.ndarray, b: np.ndarray, nx: float, ny: float, nz: float) -> float:
    """theta (n . gamma) of the segment a -> b (points relative to the receiver): n . the
    integral of w x dw along the great arc from a's direction to b's."""
    la = np.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    lb = np.sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2])
    if la == 0.0 or lb == 0.0:
        return 0.0
    cx = a[1] * b[2] - a[2] * b[1]
    cy = a[2] * b[0] - a[0] * b[2]
    cz = a[0] * b[1] - a[1] * b[0]
    lc = np.sqrt(cx * cx + cy * cy + cz * cz)
    if lc == 0.0:
        return 0.0
    cos_t = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) / (la * lb)
    theta = np.arccos(min(1.0, max(-1.0, cos_t)))
    return theta * (cx * nx + cy * ny + cz * nz) / lc


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _in_cap(q: np.ndarray, ax: float, ay: float, az: float, cos_c: float) -> bool:
    """Whether direction q lies within the cap of directions at most acos(cos_c) from a."""
    g = q[0] * ax + q[1] * ay + q[2] * az
    return g >= 0.0 and g * g >= cos_c * cos_c * (q[0] * q[0] + q[1] * q[1] + q[2] * q[2])


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _cap_form(poly: np.ndarray, m: int, nx: float, ny: float, nz: float, ax: float,
              ay: float, az: float, cos_c: float) -> float:
    """n . the integral of w x dw around the boundary of (the convex polygon ``poly[:m]``,
    points relative to the receiver, seen as directions) intersected with the cap of
    directions within acos(cos_c) < 90 degrees of the unit axis a: the polygon's edges
    inside the cap, and between them arcs of the cap's rim, w(phi) = C a + S e(phi), whose
    integral is closed: -C S [sin(phi) u - cos(phi) v] + S^2 a phi (u x v = a)."""
    sin_c = np.sqrt(max(0.0, 1.0 - cos_c * cos_c))
    # A tangent basis of the cap, u x v = a.
    if abs(ax) < 0.9:
        ux, uy, uz = 0.0, az, -ay
    else:
        ux, uy, uz = -az, 0.0, ax
    lu = np.sqrt(ux * ux + uy * uy + uz * uz)
    ux, uy, uz = ux / lu, uy / lu, uz / lu
    vx, vy, vz = ay * uz - az * uy, az * ux - ax * uz, ax * uy - ay * ux
    # The polygon's sense about a as seen from the receiver: that of its vector area
    # against any of its points (central projection keeps it); the rim is walked likewise.
    sx = sy = sz = 0.0
    for i in range(m):
        a = poly[i]
        b = poly[(i + 1) % m]
        sx += a[1] * b[2] - a[2] * b[1]
        sy += a[2] * b[0] - a[0] * b[2]
        sz += a[0] * b[1] - a[1] * b[0]
    sense = 1.0 if sx * poly[0, 0] + sy * poly[0, 1] + sz * poly[0, 2] > 0 else -1.0
    # Per edge the parameter interval [t0, t1] inside the cap (one interval: the cap's cone
    # is convex), from the roots of (a . q)^2 - C^2 |q|^2 and of a . q.
    seg = np.empty((m, 2, 3))
    has = np.zeros(m, dtype=np.bool_)
    enters = np.zeros(m, dtype=np.bool_)
    leaves = np.zeros(m, dtype=np.bool_)
    cuts = np.empty(6)
    q = np.empty(3)
    for i in range(m):
        a = poly[i]
        b = poly[(i + 1) % m]
        dx, dy, dz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
        g0 = a[0] * ax + a[1] * ay + a[2] * az
        g1 = dx * ax + dy * ay + dz * az
        qa = g1 * g1 - cos_c * cos_c * (dx * dx + dy * dy + dz * dz)
        qb = 2.0 * (g0 * g1 - cos_c * cos_c * (a[0] * dx + a[1] * dy + a[2] * dz))
        qc = g0 * g0 - cos_c * cos_c * (a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
        k = 0
        cuts[k] = 0.0
        k += 1
        if qa != 0.0:
            disc = qb * qb - 4.0 * qa * qc
            if disc > 0.0:
                r = np.sqrt(disc)
                for t in ((-qb - r) / (2.0 * qa), (-qb + r) / (2.0 * qa)):
                    if 0.0 < t < 1.0:
                        cuts[k] = t
                        k += 1
        elif qb != 0.0 and 0.0 < -qc / qb < 1.0:
            cuts[k] = -qc / qb
            k += 1
        if g1 != 0.0 and 0.0 < -g0 / g1 < 1.0:
            cuts[k] = -g0 / g1
            k += 1
        cuts[k] = 1.0
        k += 1
        cuts[:k].sort()
        t0, t1 = 2.0, -1.0
        for j in range(k - 1):
            tm = 0.5 * (cuts[j] + cuts[j + 1])
            for c in range(3):
                q[c] = a[c] + tm * (b[c] - a[c])
            if cuts[j + 1] > cuts[j] and _in_cap(q, ax, ay, az, cos_c):
                t0 = min(t0, cuts[j])
                t1 = max(t1, cuts[j + 1])
        if t1 > t0:
            has[i] = True
            enters[i] = t0 > 0.0
            leaves[i] = t1 < 1.0
            for c in range(3):
                seg[i, 0, c] = a[c] + t0 * (b[c] - a[c])
                seg[i, 1, c] = a[c] + t1 * (b[c] - a[c])
    total = 0.0
    rim = 0.0  # n . the rim's integral
    any_seg = False
    for i in range(m):
        if not has[i]:
            continue
        any_seg = True
        total += _edge_term(seg[i, 0], seg[i, 1], nx, ny, nz)
        if not leaves[i]:
            continue
        # The rim from where this edge leaves the cap to where the next one enters it.
        for s in range(1, m + 1):
            j = (i + s) % m
            if has[j] and enters[j]:
                break
        else:
            continue
        e, f = seg[i, 1], seg[j, 0]
        p0 = np.arctan2(e[0] * vx + e[1] * vy + e[2] * vz, e[0] * ux + e[1] * uy + e[2] * uz)
        p1 = np.arctan2(f[0] * vx + f[1] * vy + f[2] * vz, f[0] * ux + f[1] * uy + f[2] * uz)
        dphi = (sense * (p1 - p0)) % (2.0 * np.pi) * sense
        ds, dc = np.sin(p1) - np.sin(p0), np.cos(p1) - np.cos(p0)
        rim += (-cos_c * sin_c * (ds * (ux * nx + uy * ny + uz * nz)
                                  - dc * (vx * nx + vy * ny + vz * nz))
                + sin_c * sin_c * dphi * (ax * nx + ay * ny + az * nz))
    if not any_seg:
        # No edge meets the cap: it lies wholly inside the polygon (a on the inner side of
        # every edge) or wholly outside it.
        for i in range(m):
            a = poly[i]
            b = poly[(i + 1) % m]
            w = ((a[1] * b[2] - a[2] * b[1]) * ax + (a[2] * b[0] - a[0] * b[2]) * ay
                 + (a[0] * b[1] - a[1] * b[0]) * az)
            if w * sense <= 0.0:
                return 0.0
        rim = sense * 2.0 * np.pi * sin_c * sin_c * (ax * nx + ay * ny + az * nz)
    return total + rim


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _triangle_form(px: float, py: float, pz: float, nx: float, ny: float, nz: float,
                   tri: np.ndarray, ax: float, ay: float, az: float, cos_c: float) -> float:
    """sum_i theta_i (n . gamma_i) / 2 for triangle ``tri`` (3, 3) seen from point p with
    normal n, clipped to the hemisphere n . (q - p) >= 0 and, when cos_c > -1, to the cap
    of directions from p within acos(cos_c) of the unit axis a (a spot's cone, seen from
    p); its absolute value (the sign is the winding as seen from p)."""
    # Sutherland-Hodgman against the tangent plane: at most 4 vertices.
    poly = np.empty((4, 3))
    m = 0
    for i in range(3):
        a = tri[i]
        b = tri[(i + 1) % 3]
        da = (a[0] - px) * nx + (a[1] - py) * ny + (a[2] - pz) * nz
        db = (b[0] - px) * nx + (b[1] - py) * ny + (b[2] - pz) * nz
        if da >= 0:
            poly[m, 0] = a[0] - px
            poly[m, 1] = a[1] - py
            poly[m, 2] = a[2] - pz
            m += 1
        if (da >= 0) != (db >= 0):
            t = da / (da - db)
            for k in range(3):
                poly[m, k] = a[k] + t * (b[k] - a[k]) - (px, py, pz)[k]
            m += 1
    if m < 3:
        return 0.0
    if cos_c > -1.0:
        return abs(_cap_form(poly, m, nx, ny, nz, ax, ay, az, cos_c)) / 2.0
    total = 0.0
    for i in range(m):
        total += _edge_term(poly[i], poly[(i + 1) % m], nx, ny, nz)
    return abs(total) / 2.0


# Below this many (point, light triangle) pairs the irradiance runs on one thread: a
# parallel region costs more to start than the work (the same bits either way).  Two
# kernels over one body: a serial branch inside the parallel kernel ran ~300x slower.
PARALLEL_MIN_PAIRS = 1 << 14


@nb.njit(cache=True, parallel=True, error_model="numpy")
def _irradiance(points: np.ndarray, normals: np.ndarray, tris: np.ndarray,
                tri_normals: np.ndarray, two_sided: bool, axis: np.ndarray, cos_c: float,
                out: np.ndarray) -> None:
    for v in nb.prange(points.shape[0]):
        _irradiance_at(v, points, normals, tris, tri_normals, two_sided, axis, cos_c, out)


@nb.njit(cache=True, error_model="numpy")
def _irradiance_serial(points: np.ndarray, normals: np.ndarray, tris: np.ndarray,
                       tri_normals: np.ndarray, two_sided: bool, axis: np.ndarray,
                       cos_c: float, out: np.ndarray) -> None:
    for v in range(points.shape[0]):
        _irradiance_at(v, points, normals, tris, tri_normals, two_sided, axis, cos_c, out)


@nb.njit(cache=True, inline="always", error_model="numpy")
def _irradiance_at(v: int, points: np.ndarray, normals: np.ndarray, tris: np.ndarray,
                   tri_normals: np.ndarray, two_sided: bool, axis: np.ndarray, cos_c: float,
                   out: np.ndarray) -> None:
    px, py, pz = points[v, 0], points[v, 1], points[v, 2]
    nx, ny, nz = normals[v, 0], normals[v, 1], normals[v, 2]
    e = 0.0
    for t in range(tris.shape[0]):
        c = (tris[t, 0] + tris[t, 1] + tris[t, 2]) / 3.0
        side = ((px - c[0]) * tri_normals[t, 0] + (py - c[1]) * tri_normals[t, 1]
                + (pz - c[2]) * tri_normals[t, 2])
        # The front emits towards the axis, so p sees it in the directions around
        # -axis; a two-sided light's back the opposite way.
        s = -1.0 if side > 0 else 1.0
        if side > 0 or (two_sided and side < 0):
            e += _triangle_form(px, py, pz, nx, ny, nz, tris[t], s * axis[0],
                                s * axis[1], s * axis[2], cos_c)
    out[v] = e


def polygon_irradiance(points: np.ndarray, normals: np.ndarray, positions: np.ndarray,
                       triangles: np.ndarray, radiance: float = 1.0,
                       two_sided: bool = False, axis: np.ndarray | None = None,
                       angle: float = 180.0) -> np.ndarray:
    """Unshadowed irradiance (V,) at ``points`` (V, 3) with unit ``normals`` (V, 3) from
    the light mesh (``positions`` (N, 3), ``triangles`` (M, 3)) emitting ``radiance``
    uniformly from the front side of each triangle (both sides if ``two_sided``).  A spot
    (``angle`` < 180 degrees, full cone, about the unit world ``axis`` (3,)) emits from
    each point of its front only into the cone of half-angle ``angle`` / 2 about ``axis``
    (from its back, when two-sided, about -axis): per triangle, the part of it inside
    that cone as seen from the point, with the cone's rim integrated in closed form.
    Units: radiance units times steradians (W/m^2 for radiance in W/(m^2 sr))."""
    tri = np.ascontiguousarray(np.asarray(positions, np.float64)[np.asarray(triangles)])
    tn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    tn /= np.maximum(np.linalg.norm(tn, axis=1, keepdims=True), 1e-300)
    spot = angle < 180.0
    if spot and axis is None:
        raise ValueError("a spot (angle < 180) needs its axis")
    ax = np.zeros(3) if not spot else np.asarray(axis, np.float64) / np.linalg.norm(axis)
    cos_c = float(np.cos(np.radians(angle) / 2)) if spot else -2.0
    out = np.empty(len(points))
    kernel = _irradiance if len(points) * len(tri) >= PARALLEL_MIN_PAIRS else _irradiance_serial
    kernel(np.ascontiguousarray(points, np.float64),
                np.ascontiguousarray(normals, np.float64), tri, tn, bool(two_sided), ax,
                cos_c, out)
    return out * radiance


def reinhard(hdr: np.ndarray, exposure: float = 1.0) -> np.ndarray:
    """Reinhard tone mapping of linear HDR values: c' = e c / (1 + e c), in [0, 1)."""
    c = np.maximum(np.asarray(hdr, dtype=np.float64) * exposure, 0.0)
    return c / (1.0 + c)


def to_srgb8(linear: np.ndarray) -> np.ndarray:
    """Linear [0, 1] values to 8-bit sRGB (the standard piecewise transfer curve)."""
    c = np.clip(linear, 0.0, 1.0)
    s = np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055)
    return np.rint(s * 255.0).astype(np.uint8)
