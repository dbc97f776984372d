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
def _triangle_form(px: float, py: float, pz: float, nx: float, ny: float, nz: float,
                   tri: np.ndarray) -> float:
    """sum_i theta_i (n . gamma_i) / 2 for triangle ``tri`` (3, 3) seen from point p with
    normal n, clipped to the hemisphere n . (q - p) >= 0; its absolute value (the sign is
    the winding as seen from p)."""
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
    total = 0.0
    for i in range(m):
        a = poly[i]
        b = poly[(i + 1) % m]
        la = np.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
        lb = np.sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2])
        if la == 0.0 or lb == 0.0:
            continue
        cx = a[1] * b[2] - a[2] * b[1]
        cy = a[2] * b[0] - a[0] * b[2]
        cz = a[0] * b[1] - a[1] * b[0]
        lc = np.sqrt(cx * cx + cy * cy + cz * cz)
        if lc == 0.0:
            continue
        cos_t = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) / (la * lb)
        theta = np.arccos(min(1.0, max(-1.0, cos_t)))
        total += theta * (cx * nx + cy * ny + cz * nz) / lc
    return abs(total) / 2.0


@nb.njit(cache=True, parallel=True, error_model="numpy")
def _irradiance(points: np.ndarray, normals: np.ndarray, tris: np.ndarray,
                tri_normals: np.ndarray, two_sided: bool, out: np.ndarray) -> None:
    for v in nb.prange(points.shape[0]):
        px, py, pz = points[v, 0], points[v, 1], points[v, 2]
        nx, ny, nz = normals[v, 0], normals[v, 1], normals[v, 2]
        e = 0.0
        for t in range(tris.shape[0]):
            c = (tris[t, 0] + tris[t, 1] + tris[t, 2]) / 3.0
            side = ((px - c[0]) * tri_normals[t, 0] + (py - c[1]) * tri_normals[t, 1]
                    + (pz - c[2]) * tri_normals[t, 2])
            if side > 0 or (two_sided and side < 0):
                e += _triangle_form(px, py, pz, nx, ny, nz, tris[t])
        out[v] = e


def polygon_irradiance(points: np.ndarray, normals: np.ndarray, positions: np.ndarray,
                       triangles: np.ndarray, radiance: float = 1.0,
                       two_sided: bool = False) -> np.ndarray:
    """Unshadowed irradiance (V,) at ``points`` (V, 3) with unit ``normals`` (V, 3) from
    the light mesh (``positions`` (N, 3), ``triangles`` (M, 3)) emitting ``radiance``
    uniformly from the front side of each triangle (both sides if ``two_sided``).
    Units: radiance units times steradians (W/m^2 for radiance in W/(m^2 sr))."""
    tri = np.ascontiguousarray(np.asarray(positions, np.float64)[np.asarray(triangles)])
    tn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    tn /= np.maximum(np.linalg.norm(tn, axis=1, keepdims=True), 1e-300)
    out = np.empty(len(points))
    _irradiance(np.ascontiguousarray(points, np.float64),
                np.ascontiguousarray(normals, np.float64), tri, tn, bool(two_sided), out)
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
