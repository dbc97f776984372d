"""The shaded image and the debugging views.

Visibility comes from the pipeline (so both backends agree): an ID pass draws every
triangle with its index encoded in its color, then each pixel's triangle is intersected
exactly with the camera ray through the pixel centre to get perspective-correct
barycentrics, which interpolate the per-vertex lighting of a ``SampleResult``.  Shading:
diffuse albedo (material color or texture) x irradiance / pi, plus an energy-normalised
Phong lobe toward each light scaled by its unshadowed irradiance and interpolated
visibility; then Reinhard tone mapping with an exposure, then sRGB.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from . import diagnostics
from .geometry import box_corners, camera_matrix, fit_frusta
from .lighting import reinhard, to_srgb8

if TYPE_CHECKING:  # annotations only: no import at run time
    from .result import SampleResult
    from .scene import Camera, Scene


def id_buffer(scene: Scene, backend: str = "soft") -> np.ndarray:
    """(H, W) int64: 1 + the global index of the triangle seen at each pixel of the camera
    (objects first, in order, then lights), 0 where nothing is."""
    from . import create_context

    cam = scene.camera
    w, h = (int(v) for v in cam.size)
    ctx = create_context(w, h, backend=backend)
    mvp = camera_matrix(cam).astype(np.float32)
    ctx.depth_test = True
    ctx.clear(color=(0, 0, 0, 0), depth=1.0)
    base = 1
    for m in [*scene.objects, *scene.lights]:
        tri = np.asarray(m.triangles)
        ids = np.repeat(np.arange(base, base + len(tri)), 3)
        rgb = np.stack([(ids >> 16) & 255, (ids >> 8) & 255, ids & 255], axis=1) / 255.0
        mesh = ctx.mesh(np.asarray(m.positions)[tri.reshape(-1)],
                        np.arange(3 * len(tri)).reshape(-1, 3))
        ctx.draw(mesh, mvp=mvp, colors=rgb)
        base += len(tri)
    c = ctx.read_color().astype(np.int64)
    return (c[..., 0] << 16) | (c[..., 1] << 8) | c[..., 2]


def pixel_rays(camera: Camera, offset: tuple[float, float] = (0.0, 0.0)
               ) -> tuple[np.ndarray, np.ndarray]:
    """Camera ray origins (3,) and unit directions (H, W, 3) through pixel centres (row 0 at
    the bottom, as the buffers), moved by ``offset`` (x, y) pixels."""
    w, h = (int(v) for v in camera.size)
    inv = np.linalg.inv(camera_matrix(camera))
    xs = (np.arange(w) + 0.5 + offset[0]) / w * 2 - 1
    ys = (np.arange(h) + 0.5 + offset[1]) / h * 2 - 1
    X, Y = np.meshgrid(xs, ys)
    ndc = np.stack([X, Y, np.ones_like(X), np.ones_like(X)], axis=-1)
    far = ndc @ inv.T
    far = far[..., :3] / far[..., 3:]
    eye = np.asarray(camera.eye, dtype=np.float64)
    d = far - eye
    return eye, d / np.linalg.norm(d, axis=-1, keepdims=True)


def _barycentrics(eye: np.ndarray, dirs: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Barycentric weights (P, 3) of rays (P, 3) from ``eye`` hitting the planes of
    triangles ``tri`` (P, 3, 3) (Moller-Trumbore, without the inside test)."""
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    pv = np.cross(dirs, e2)
    det = np.einsum("ij,ij->i", e1, pv)
    det = np.where(np.abs(det) > 1e-300, det, 1e-300)
    tv = eye - tri[:, 0]
    u = np.einsum("ij,ij->i", tv, pv) / det
    qv = np.cross(tv, e1)
    v = np.einsum("ij,ij->i", dirs, qv) / det
    return np.stack([1 - u - v, u, v], axis=1)


def object_pixels(scene: Scene, ids: np.ndarray, eye: np.ndarray, dirs: np.ndarray):
    """For each object seen in the ID buffer ``ids``, yield (object index, object, pixel
    mask (H, W), the seen triangles' vertex indices (P, 3), their barycentrics (P, 3) at
    the pixel centres' rays)."""
    base = 1
    for k, o in enumerate(scene.objects):
        tri = np.asarray(o.triangles)
        mask = (ids >= base) & (ids < base + len(tri))
        base += len(tri)
        if mask.any():
            corners = tri[ids[mask] - (base - len(tri))]
            yield k, o, mask, corners, _barycentrics(eye, dirs[mask],
                                                     np.asarray(o.positions)[corners])


def render(scene: Scene, result: SampleResult, backend: str = "soft", exposure: float = 1.0,
           specular: bool = True) -> np.ndarray:
    """The shaded camera view (H, W, 3) uint8 sRGB, row 0 at the top (ready to save)."""
    cam = scene.camera
    if cam is None:
        raise ValueError("rendering needs a camera in the scene")
    diagnostics.check_camera(scene)
    ids = id_buffer(scene, backend)
    eye, dirs = pixel_rays(cam)
    # The rays through the next pixel centres in x and y: a textured pixel's footprint.
    steps = [pixel_rays(cam, step)[1] for step in ((1.0, 0.0), (0.0, 1.0))]
    textures: dict[int, list[np.ndarray]] = {}  # mip pyramids, built once per texture
    hdr = np.zeros(ids.shape + (3,))
    irr = result.irradiance.sum(axis=1)  # (V, 3)
    for k, o, mask, corners, bary in object_pixels(scene, ids, eye, dirs):
        rows = result.object_vertices[k][corners]  # result rows of the 3 vertices
        e = np.einsum("pk,pkc->pc", bary, irr[rows])
        tri = np.asarray(o.positions)[corners]
        color = _albedo(o, corners, bary, [_barycentrics(eye, d[mask], tri) for d in steps],
                        textures) * e / np.pi
        if specular:
            color += _phong(o, scene, result, corners, rows, bary, dirs[mask])
        hdr[mask] = color
    base = 1 + sum(len(o.triangles) for o in scene.objects)
    for light in scene.lights:
        mask = (ids >= base) & (ids < base + len(light.triangles))
        hdr[mask] = np.asarray(light.color) * light.intensity
        base += len(light.triangles)
    return to_srgb8(reinhard(hdr, exposure))[::-1]


def _albedo(o, corners: np.ndarray, bary: np.ndarray, steps: list[np.ndarray],
            textures: dict[int, list[np.ndarray]]) -> np.ndarray:
    """Linear diffuse albedo (P, 3) of object ``o`` at pixels whose rays meet triangles
    ``corners`` (P, 3) at barycentrics ``bary`` (P, 3): the material color, or its texture
    filtered as GL's GL_NEAREST magnification and GL_LINEAR_MIPMAP_LINEAR minification.
    ``steps``: the barycentrics, in the same triangles' planes, of the rays through the
    next pixel centre in x and in y; their uv differences are the pixel's footprint, which
    picks the mip level.  ``textures`` caches the pyramids by texture."""
    mat = o.material
    tex = getattr(mat, "texture", None)
    uvs = getattr(o, "uvs", None)
    if tex is None or uvs is None:
        return np.broadcast_to(np.asarray(mat.color, dtype=np.float64), (len(bary), 3))
    uvs = np.asarray(uvs)[corners]
    uv = np.einsum("pk,pkc->pc", bary, uvs)
    levels = textures.setdefault(id(tex), mip_levels(tex))
    size = np.array(tex.shape[1::-1], dtype=np.float64)  # (width, height) texels
    # GL's scale factor: the longer of the footprint's two sides, in level-0 texels.
    rho = np.max([np.linalg.norm((np.einsum("pk,pkc->pc", s, uvs) - uv) * size, axis=1)
                  for s in steps], axis=0)
    with np.errstate(divide="ignore"):
        lod = np.log2(rho)
    out = np.empty((len(uv), 3))
    mag = ~(lod > 0)  # NaN (a degenerate footprint) magnifies too
    out[mag] = _nearest(levels[0], uv[mag])
    lod = np.minimum(lod[~mag], len(levels) - 1)
    lo = np.floor(lod).astype(int)
    f = (lod - lo)[:, None]
    hi = np.minimum(lo + 1, len(levels) - 1)
    out[~mag] = (1 - f) * _bilinear(levels, lo, uv[~mag]) + f * _bilinear(levels, hi, uv[~mag])
    return out


def mip_levels(texture: np.ndarray) -> list[np.ndarray]:
    """The mip pyramid of an sRGB uint8 ``texture`` (H, W, 3|4): level 0 is its RGB as
    stored (decoded to linear on lookup), each later level the area average of the one
    before at half its size (rounded down, at least 1), in linear light as float32, down
    to 1 x 1.  Linear averages: a black and white checker averages to linear 0.5 (sRGB
    188), as the eye sees it from afar."""
    level = np.asarray(texture)[..., :3]
    levels = [level]
    while level.shape[0] > 1 or level.shape[1] > 1:
        level = _shrink(_shrink(_linear(level), 0), 1).astype(np.float32)
        levels.append(level)
    return levels


def _linear(texels: np.ndarray) -> np.ndarray:
    """Texel values as linear float64: sRGB uint8 decoded (textures are stored in sRGB;
    lighting is linear), linear levels as they are."""
    if texels.dtype != np.uint8:
        return texels.astype(np.float64)
    srgb = texels / 255.0
    return np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)


def _shrink(a: np.ndarray, axis: int) -> np.ndarray:
    """``a`` area-averaged along ``axis`` to half its length (rounded down, at least 1):
    output texel i covers input [i s, (i + 1) s), s = n / m, with fractional weights at
    its ends (s > 2 when n is odd)."""
    n = a.shape[axis]
    m = max(1, n // 2)
    s = n / m
    lo = np.arange(m) * s
    out = np.zeros(a.shape[:axis] + (m,) + a.shape[axis + 1:])
    shape = [1] * a.ndim
    shape[axis] = m
    for t in range(int(np.ceil(s)) + 1):
        j = np.floor(lo).astype(int) + t
        w = np.clip(np.minimum(lo + s, j + 1) - np.maximum(lo, j), 0.0, None) / s
        out += np.take(a, np.minimum(j, n - 1), axis=axis) * w.reshape(shape)
    return out


def _nearest(level: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """The linear texel (P, 3) of ``level`` (h, w, 3) holding each uv (P, 2), repeating
    (GL_NEAREST); v = 0 is the image's bottom row."""
    h, w = level.shape[:2]
    x = np.clip((uv[:, 0] % 1.0) * w, 0, w - 1).astype(int)
    y = np.clip((1.0 - uv[:, 1] % 1.0) * h, 0, h - 1).astype(int)
    return _linear(level[y, x])


def _bilinear(levels: list[np.ndarray], index: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear lookups (P, 3), repeating: pixel p reads level ``index[p]`` at ``uv[p]``."""
    out = np.empty((len(uv), 3))
    for i in np.unique(index):
        sel = index == i
        level = levels[i]
        h, w = level.shape[:2]
        # Texel centres at (i + 0.5) / w in u; rows from the top, so y runs down in v.
        x = uv[sel, 0] * w - 0.5
        y = (1.0 - uv[sel, 1]) * h - 0.5
        x0, y0 = np.floor(x), np.floor(y)
        fx, fy = (x - x0)[:, None], (y - y0)[:, None]
        x0, y0 = x0.astype(int) % w, y0.astype(int) % h
        x1, y1 = (x0 + 1) % w, (y0 + 1) % h
        t = [_linear(level[yy, xx]) for yy in (y0, y1) for xx in (x0, x1)]
        out[sel] = (1 - fy) * ((1 - fx) * t[0] + fx * t[1]) + fy * ((1 - fx) * t[2] + fx * t[3])
    return out


def _phong(o, scene, result, corners, rows, bary, dirs) -> np.ndarray:
    mat = o.material
    ks = np.asarray(getattr(mat, "specular", (0.0, 0.0, 0.0)), dtype=np.float64)
    if not ks.any() or result.method == "lq":
        return 0.0
    shin = float(getattr(mat, "shininess", 32.0))
    pos = np.einsum("pk,pkc->pc", bary, np.asarray(o.positions)[corners])
    nrm = np.einsum("pk,pkc->pc", bary, np.asarray(o.normals)[corners])
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
    out = np.zeros((len(bary), 3))
    for i, light in enumerate(scene.lights):
        ld = np.asarray(light.center) - pos
        ld /= np.maximum(np.linalg.norm(ld, axis=1, keepdims=True), 1e-300)
        r = 2 * np.einsum("ij,ij->i", nrm, ld)[:, None] * nrm - ld
        lobe = np.maximum(np.einsum("ij,ij->i", r, -dirs), 0.0) ** shin * (shin + 2) / (2 * np.pi)
        e = np.einsum("pk,pkc->pc", bary, result.unshadowed[rows, i])
        vis = np.einsum("pk,pk->p", bary, result.visibility[rows, i])
        out += ks * e * (lobe * vis)[:, None]
    return out


def _interpolated(scene, values: np.ndarray, result, backend: str) -> tuple:
    """Per-pixel interpolation of per-result-row ``values`` (V,) over the camera view;
    returns (image (H, W) float with NaN where no object is, light mask (H, W))."""
    ids = id_buffer(scene, backend)
    eye, dirs = pixel_rays(scene.camera)
    out = np.full(ids.shape, np.nan)
    for k, _, mask, corners, bary in object_pixels(scene, ids, eye, dirs):
        out[mask] = np.einsum("pk,pk->p", bary, values[result.object_vertices[k][corners]])
    base = 1 + sum(len(o.triangles) for o in scene.objects)
    return out, ids >= base


def lit_map(scene: Scene, result: SampleResult, backend: str = "soft") -> np.ndarray:
    """The seed's lit/unlit debugging view (H, W, 3) uint8, row 0 at the top: green where
    the interpolated passed-sample count is > 0, red where it is 0 (vertices never
    sampled count as 0), white on the lights, black elsewhere."""
    lit = (result.counts.sum(axis=1) > 0).astype(np.float64)
    img, lights = _interpolated(scene, lit, result, backend)
    out = np.zeros(img.shape + (3,), dtype=np.uint8)
    out[img >= 0.5] = (0, 200, 0)
    out[img < 0.5] = (200, 0, 0)
    out[lights] = (255, 255, 255)
    return out[::-1]


STAGE_COLORS = {0: (170, 170, 170), 1: (220, 60, 60), 2: (240, 160, 40), 3: (230, 220, 60)}


def culling_view(scene: Scene, result: SampleResult, backend: str = "soft") -> np.ndarray:
    """The culling-stages debugging view (H, W, 3) uint8, row 0 at the top: objects kept in
    grey, culled by stage 1 (view frustum) red, 2 (view occlusion) orange, 3 (light frusta)
    yellow; every object's bounding box outlined in a darker shade of its color."""
    from skimage.draw import line


    ids = id_buffer(scene, backend)
    out = np.zeros(ids.shape + (3,), dtype=np.uint8)
    base = 1
    for k, o in enumerate(scene.objects):
        n = len(o.triangles)
        out[(ids >= base) & (ids < base + n)] = STAGE_COLORS[int(result.culled_by[k])]
        base += n
    out[ids >= base] = (255, 255, 255)
    h, w = ids.shape
    mvp = camera_matrix(scene.camera)
    edges = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    for k, o in enumerate(scene.objects):
        c = np.concatenate([box_corners(o.bounds), np.ones((8, 1))], axis=1) @ mvp.T
        if (c[:, 3] <= 1e-9).any():
            continue  # a box reaching behind the eye: no honest 2D outline
        px = (c[:, 0] / c[:, 3] + 1) / 2 * w
        py = (c[:, 1] / c[:, 3] + 1) / 2 * h
        for a, b in edges:
            if max(abs(px[a]), abs(px[b]), abs(py[a]), abs(py[b])) > 8 * max(w, h):
                continue
            rr, cc = line(int(py[a]), int(px[a]), int(py[b]), int(px[b]))
            ok = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
            # Outlines in a darker shade of the stage's color, to show over the objects.
            out[rr[ok], cc[ok]] = np.array(STAGE_COLORS[int(result.culled_by[k])]) // 2
    return out[::-1]


def debug_vertex(scene: Scene, result: SampleResult, index: int, light: int = 0,
                 resolution: int = 256,
                 backend: str = "soft", occluders: str = "all") -> np.ndarray:
    """The seed's sampling view of result row ``index`` toward ``light``: the hq query
    frustum rendered to color at ``resolution``, the light blue, occluders green
    (H, W, 3) uint8, row 0 at the top.  ValueError when the vertex does not see the light."""
    from . import create_context
    from .stages import light as light_stage

    if not 0 <= index < len(result.positions):
        raise ValueError(f"vertex index {index} is out of range [0, {len(result.positions)})")
    if occluders not in ("all", "receivers"):
        raise ValueError(f"occluders must be 'all' or 'receivers', got {occluders!r}")
    if not 0 <= light < len(scene.lights):
        raise ValueError(f"light index {light} is out of range [0, {len(scene.lights)})")
    lt = scene.lights[light]
    p = result.positions[index][None]
    n = result.normals[index][None]
    side = light_stage.lit_sides(lt, p, n)[0]
    if side < 0:
        raise ValueError(f"vertex {index} does not see light {lt.name!r} (behind a plane or "
                         "outside the angle of influence)")
    scale = float(np.linalg.norm(np.subtract(*scene.bounds[::-1])))
    mvp, _, _ = fit_frusta(p + n * 1e-5 * scale, np.asarray(lt.center)[None],
                           box_corners(lt.bounds)[None], np.array([1e-4 * scale]),
                           float(np.tan(np.radians(85.0))))
    ctx = create_context(resolution, resolution, backend=backend)
    m = mvp[0].astype(np.float32)
    ctx.depth_test = True
    ctx.clear(color=(0, 0, 0, 1), depth=1.0)
    # The occluders sample() used: every object stage 3 kept, or only the receivers.
    drawn = result.culled_by == 0 if occluders == "receivers" else result.culled_by != 3
    for o, on in zip(scene.objects, drawn, strict=True):
        if on:
            ctx.draw(ctx.mesh(o.positions, o.triangles), mvp=m, color=(0, 0.8, 0, 1))
    ctx.cull_face = ("back", "front")[side]
    ctx.depth_mask = False
    ctx.draw(ctx.mesh(lt.positions, lt.triangles), mvp=m, color=(0.2, 0.4, 1.0, 1))
    return ctx.read_color()[::-1, :, :3]


def lit_mesh(scene: Scene, result: SampleResult, path: str | Path, exposure: float = 1.0) -> Path:
    """Write the scene's objects, baked, as a PLY or glTF (.glb / .gltf) file by ``path``'s
    suffix that MeshLab and Blender open; returns the path.  Each vertex carries its
    linear irradiance summed over the lights as floats (PLY ``irradiance_r/g/b``, glTF
    ``_IRRADIANCE``) and its color, diffuse albedo x irradiance / pi tone mapped: 8-bit
    sRGB in the PLY, linear float ``COLOR_0`` in glTF; after global illumination also
    its direct and indirect parts (PLY ``direct_r/g/b``, ``indirect_r/g/b``; glTF
    ``_DIRECT``, ``_INDIRECT``).  Vertices and faces are each
    object's own, in order (``softocc.meshio``).  Axes: glTF is y-up by specification,
    so a .glb / .gltf is always written y-up; a PLY in the source model's own axes
    (``scene.up``), so it lies over the model it was baked from."""
    from .meshio import BakedPart, write_mesh
    from .scene.loaders import Y_UP

    gltf = Path(path).suffix.lower() in (".glb", ".gltf")
    # Row vectors: world = model @ R.T, so model = world @ R (R = Y_UP's rotation).
    axes = Y_UP[:3, :3] if gltf or scene.up == "y" else np.eye(3)
    irr = result.irradiance.sum(axis=1)
    parts = []
    for k, o in enumerate(scene.objects):
        e = irr[result.object_vertices[k]]
        color = reinhard(np.asarray(o.material.color) * e / np.pi, exposure)
        rows = result.object_vertices[k]
        extra = {q: getattr(result, q)[rows] for q in ("direct", "indirect")
                 if getattr(result, q) is not None}
        parts.append(BakedPart(o.name, np.asarray(o.positions) @ axes,
                               np.asarray(o.normals) @ axes, np.asarray(o.triangles),
                               to_srgb8(color), color, e, extra))
    return write_mesh(path, parts)
