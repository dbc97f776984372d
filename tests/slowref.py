"""A slow, obviously-correct reference rasterizer: the contract softocc's kernels must meet.

Written from the specification (llvmpipe's rules), not from softocc.raster, and in plain
Python: every float32 step is a numpy.float32 scalar operation (IEEE, one rounding each),
the one fused multiply-add is computed exactly with fractions.Fraction and rounded once,
and edge functions are exact Python integers.  One vertex, one triangle, one pixel at a
time, tinyrenderer style.

    counts = rasterize_mesh(positions, triangles, size=(w, h), viewport=..., scissor=...)

gives the (h, w) image of how many fragments land on each pixel (row 0 = bottom).
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

f32 = np.float32


# ---- float32 arithmetic ----------------------------------------------------------------
def round_f32(r: Fraction) -> np.float32:
    """The float32 nearest to the exact rational ``r`` (ties to even)."""
    guess = f32(float(r))  # float(r) is correctly rounded to float64: within 1 ulp32 of r
    assert np.isfinite(guess)
    cands = (np.nextafter(guess, f32(-np.inf)), guess, np.nextafter(guess, f32(np.inf)))

    def key(c: np.float32) -> tuple[Fraction, int]:
        odd = int(np.array(c, dtype=np.float32).view(np.uint32)) & 1
        return abs(Fraction(float(c)) - r), odd

    return min(cands, key=key)


def fma32(a: np.float32, b: np.float32, c: np.float32) -> np.float32:
    """float32(a * b + c) with a single rounding."""
    return round_f32(Fraction(float(a)) * Fraction(float(b)) + Fraction(float(c)))


# ---- vertex stage --------------------------------------------------------------------
def transform(p: tuple, mvp: np.ndarray) -> tuple:
    """clip_i = ((m_i0*x + m_i1*y) + m_i2*z) + m_i3*w, each operation in float32."""
    x, y, z, w = (f32(c) for c in p)
    m = np.asarray(mvp, dtype=np.float32)
    return tuple(((m[i, 0] * x + m[i, 1] * y) + m[i, 2] * z) + m[i, 3] * w for i in range(4))


def distance(p: int, v: tuple) -> np.float32:
    """Signed distance-like value of clip vertex ``v`` to plane ``p``: inside iff >= 0."""
    x, y, z, w = v[:4]
    return (w - x, x + w, w - y, y + w, z + w, w - z)[p]


def outcode(v: tuple) -> int | None:
    """Bit p set iff v is outside plane p; None if any distance is NaN."""
    code = 0
    for p in range(6):
        d = distance(p, v)
        if np.isnan(d):
            return None
        if d < 0:
            code |= 1 << p
    return code


# ---- clipping (Sutherland-Hodgman, Mesa's do_clip_tri) -----------------------------------
def lerp(a: tuple, b: tuple, t: np.float32) -> tuple:
    """a + t * (b - a) in float32; the result is a vertex made by clipping."""
    return tuple(a[k] + t * (b[k] - a[k]) for k in range(4)) + (False,)


def clip(poly: list, planes: int) -> list:
    """Clip polygon ``poly`` (vertices (x, y, z, w, original)) against the planes set in
    ``planes``, in increasing order; returns the clipped polygon ([] if nothing is left)."""
    for p in range(6):
        if len(poly) < 3:
            return []
        if not (planes >> p) & 1:
            continue
        out = []
        prev = poly[0]
        dprev = distance(p, prev)
        for cur in poly[1:] + poly[:1]:
            d = distance(p, cur)
            if not (np.isfinite(d) and np.isfinite(dprev)):
                return []
            if dprev >= 0:
                out.append(prev)
            if (dprev < 0) != (d < 0):
                if d < 0:  # going out: interpolate from the endpoint nearer the plane
                    if -d < dprev:
                        v = lerp(cur, prev, d / (d - dprev))
                    else:
                        v = lerp(prev, cur, -dprev / (d - dprev))
                elif -dprev < d:  # coming in
                    v = lerp(prev, cur, -dprev / (d - dprev))
                else:
                    v = lerp(cur, prev, d / (d - dprev))
                out.append(v)
            prev, dprev = cur, d
        poly = out
    if len(poly) < 3 or any(not (v[3] > 0) for v in poly):
        return []
    return poly


def clip_triangle(tri: list) -> list[list]:
    """The triangles a clip-space triangle becomes: [], [tri] or the clipped fan."""
    codes = [outcode(v) for v in tri]
    if None in codes or codes[0] & codes[1] & codes[2]:
        return []
    if codes[0] | codes[1] | codes[2] == 0:
        return [tri]
    poly = clip(tri, codes[0] | codes[1] | codes[2])
    return [[poly[i - 1], poly[i], poly[0]] for i in range(2, len(poly))]


# ---- window coordinates and snapping ---------------------------------------------------
def window(v: tuple, viewport: tuple) -> tuple:
    """(X, Y) snapped subpixels (Python ints) and float32 (xw, yw, zw) of clip vertex v."""
    x, y, z, w, original = v
    vx, vy, vw, vh = viewport
    hw, hh = f32(vw / 2), f32(vh / 2)
    cx, cy = f32(vx + vw / 2), f32(vy + vh / 2)
    half = f32(0.5)
    q = f32(1) / w  # w > 0, except at the clip-space origin (left undefined: snap raises)
    if original:  # the vertex stage's viewport transform: one fused multiply-add
        xw, yw, zw = fma32(x * q, hw, cx), fma32(y * q, hh, cy), fma32(z * q, half, half)
    else:  # the clipper's: multiply, round, add, round
        xw, yw, zw = (x * q) * hw + cx, (y * q) * hh + cy, (z * q) * half + half
    return snap(xw), snap(yw), xw, yw, zw


def snap(c: np.float32) -> int:
    """Window coordinate -> subpixels (1/256 pixel) with pixel i's centre at 256 i."""
    return int(np.rint(f32(f32(c - f32(0.5)) * f32(256))))  # rint: half to even


# ---- coverage ------------------------------------------------------------------------
def edge(a: tuple, b: tuple, p: tuple) -> int:
    """> 0 iff p is to the left of a -> b (y up)."""
    return (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])


def owns(a: tuple, b: tuple) -> bool:
    """Centres exactly on edge a -> b of a CCW triangle belong to it iff it is a left edge
    (going down) or a bottom edge (horizontal, going right)."""
    return b[1] - a[1] < 0 or (b[1] == a[1] and b[0] > a[0])


def covers(tri: list, p: tuple) -> bool:
    """Whether the CCW triangle ``tri`` of (X, Y) covers the pixel centre ``p``."""
    for a, b in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
        e = edge(a, b, p)
        if e < 0 or (e == 0 and not owns(a, b)):
            return False
    return True


def depth_at(win: list, px: float, py: float) -> float:
    """Window z of the plane through the three unsnapped window vertices at (px, py),
    clamped to [0, 1] (float64; a tolerance reference, not bit-exact)."""
    (x0, y0, z0), (x1, y1, z1), (x2, y2, z2) = ([float(c) for c in v[2:]] for v in win)
    det = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    if det == 0:
        return float("nan")
    b1 = ((px - x0) * (y2 - y0) - (x2 - x0) * (py - y0)) / det
    b2 = ((x1 - x0) * (py - y0) - (px - x0) * (y1 - y0)) / det
    return min(max(z0 + b1 * (z1 - z0) + b2 * (z2 - z0), 0.0), 1.0)


def raster(win: list, region: tuple, cull: str | None, front_face: str, counts: np.ndarray,
           depth: np.ndarray | None) -> None:
    """Add the fragments of one window-space triangle to ``counts`` (and its z to depth)."""
    (X0, Y0), (X1, Y1), (X2, Y2) = (v[:2] for v in win)
    area = (X1 - X0) * (Y2 - Y0) - (X2 - X0) * (Y1 - Y0)
    if area == 0:
        return
    front = (area > 0) == (front_face == "ccw")
    if cull == "front_and_back" or (cull == "back" and not front) or (cull == "front" and front):
        return
    if area < 0:
        win = [win[0], win[2], win[1]]
    tri = [v[:2] for v in win]
    x0, y0, x1, y1 = region
    # Only pixels whose centre lies in the triangle's bounding box can be covered.
    xs = [v[0] for v in tri]
    ys = [v[1] for v in tri]
    x0, x1 = max(x0, -(-min(xs) // 256)), min(x1, max(xs) // 256 + 1)
    y0, y1 = max(y0, -(-min(ys) // 256)), min(y1, max(ys) // 256 + 1)
    for j in range(y0, y1):
        for i in range(x0, x1):
            if covers(tri, (256 * i, 256 * j)):
                counts[j, i] += 1
                if depth is not None:
                    depth[j, i] = depth_at(win, i + 0.5, j + 0.5)


def draw_region(size: tuple, viewport: tuple, scissor: tuple | None) -> tuple:
    """Pixels [x0, x1) x [y0, y1) that fragments may land on."""
    W, H = size
    vx, vy, vw, vh = viewport
    x0, y0, x1, y1 = max(0, vx), max(0, vy), min(W, vx + vw), min(H, vy + vh)
    if scissor is not None:
        sx, sy, sw, sh = scissor
        x0, y0, x1, y1 = max(x0, sx), max(y0, sy), min(x1, sx + sw), min(y1, sy + sh)
    return x0, y0, x1, y1


def rasterize_mesh(positions: np.ndarray, triangles: np.ndarray, size: tuple,
                   mvp: np.ndarray | None = None, viewport: tuple | None = None,
                   scissor: tuple | None = None, cull: str | None = None,
                   front_face: str = "ccw", with_depth: bool = False):
    """Per-pixel fragment counts, (H, W) int64, of drawing ``triangles`` (M, 3) of
    ``positions`` (N, 3|4; w = 1 if absent; clip coordinates when ``mvp`` is None).

    With ``with_depth`` also return (H, W) float64: the z of the last fragment per pixel
    (NaN where none), as depth_func 'always' with depth writes leaves it.
    """
    W, H = size
    viewport = (0, 0, W, H) if viewport is None else tuple(viewport)
    pos = np.asarray(positions, dtype=np.float32)
    if pos.shape[1] == 3:
        pos = np.concatenate([pos, np.ones((len(pos), 1), np.float32)], axis=1)
    region = draw_region(size, viewport, scissor)
    counts = np.zeros((H, W), dtype=np.int64)
    depth = np.full((H, W), np.nan) if with_depth else None
    if viewport[2] <= 0 or viewport[3] <= 0:
        return (counts, depth) if with_depth else counts
    with np.errstate(all="ignore"):
        verts = [tuple(p) if mvp is None else transform(p, mvp) for p in pos]
        for t in np.asarray(triangles):
            tri = [tuple(f32(c) for c in verts[k]) + (True,) for k in t]
            for piece in clip_triangle(tri):
                raster([window(v, viewport) for v in piece], region, cull, front_face,
                       counts, depth)
    return (counts, depth) if with_depth else counts
