"""The stability sweeps' scenes (small, programmatic, global mode) and their truths:
Lambert's formula, the exact irradiance under parallel rectangles, the Embree reference."""

from __future__ import annotations

import itertools

import numpy as np

from ..lighting import polygon_irradiance
from ..scene.model import Light, Object, Scene
from ..scene.primitives import build, frame

# ---------------------------------------------------------------------------------------
# Scenes.


def _object(name: str, primitive: str, **params: object) -> Object:
    return build(primitive, **params).to_object(name)


def plate(name: str, size: tuple[float, float], center: tuple[float, float, float],
          normal: tuple[float, float, float] = (0.0, 0.0, 1.0), subdivisions: int = 1,
          ) -> Object:
    """A flat rectangle object (``size`` in world units along x and y of its frame)."""
    return _object(name, "plane", size=list(size), center=list(center), normal=list(normal),
                   subdivisions=subdivisions)


def box(name: str, extents: tuple[float, float, float],
        center: tuple[float, float, float]) -> Object:
    """An axis-aligned box object."""
    return _object(name, "box", extents=list(extents), center=list(center))


def quad_light(size: tuple[float, float], center: tuple[float, float, float],
               normal: tuple[float, float, float] = (0.0, 0.0, -1.0),
               intensity: float = 1.0) -> Light:
    """A one-sided quad area light of ``size`` emitting along ``normal``."""
    g = build("quad", size=list(size), center=list(center), normal=list(normal))
    return Light("light", g.positions, g.triangles, intensity=intensity)


def probe_patch(center: tuple[float, float, float], size: float, n: int,
                normal: tuple[float, float, float] = (0.0, 0.0, 1.0), seed: int = 1) -> Object:
    """The receivers of a sweep point: an (n + 1) x (n + 1) vertex grid ``size`` wide
    (world units) in the plane through ``center`` perpendicular to ``normal``, each
    vertex moved in the plane by up to 0.35 of a cell (seeded), so that the probes fall
    on the query pixels at unrelated phases."""
    g = build("plane", size=[size, size], center=list(center), normal=list(normal),
              subdivisions=n)
    f = frame(np.asarray(normal, dtype=np.float64))
    uv = np.random.default_rng(seed).uniform(-0.35, 0.35, (len(g.positions), 2)) * size / n
    pos = g.positions + uv[:, :1] * f[:, 0] + uv[:, 1:] * f[:, 1]
    return Object("probe", pos, g.triangles, g.normals, g.uvs)


def transformed(scene: Scene, scale: float = 1.0, offset: tuple = (0.0, 0.0, 0.0)) -> Scene:
    """``scene`` scaled uniformly about the origin by ``scale`` and then moved by
    ``offset`` (objects and lights; a camera is dropped)."""
    t = np.asarray(offset, dtype=np.float64)
    objs = tuple(Object(o.name, o.positions * scale + t, o.triangles, o.normals, o.uvs,
                        o.material, o.two_sided) for o in scene.objects)
    lts = tuple(Light(lt.name, lt.positions * scale + t, lt.triangles, lt.kind, lt.two_sided,
                      lt.angle, lt.intensity, lt.color) for lt in scene.lights)
    return Scene(objs, lts)


# ---------------------------------------------------------------------------------------
# Truths.


def lambert(points: np.ndarray, normals: np.ndarray, light: Light) -> np.ndarray:
    """Exact unshadowed irradiance (K,) of ``light`` at ``points`` (Lambert's formula,
    clipped to each point's hemisphere), radiance units x steradians."""
    return polygon_irradiance(points, normals, light.positions, light.triangles,
                              light.intensity, two_sided=light.two_sided)


Rect = tuple[float, float, float, float, float]  # x0, x1, y0, y1, z


def _rect_irradiance(p: np.ndarray, n: np.ndarray, r: Rect, radiance: float) -> float:
    x0, x1, y0, y1, z = r
    if not (x1 > x0 and y1 > y0):
        return 0.0
    pos = np.array([[x0, y0, z], [x0, y1, z], [x1, y1, z], [x1, y0, z]])  # emits along -z
    return float(polygon_irradiance(p[None], n[None], pos, np.array([[0, 1, 2], [0, 2, 3]]),
                                    radiance)[0])


def parallel_truth(points: np.ndarray, normals: np.ndarray, light: Rect,
                   occluders: list[Rect], radiance: float = 1.0) -> np.ndarray:
    """Exact irradiance (K,) at ``points`` below an axis-aligned rectangular light
    ``light`` = (x0, x1, y0, y1, z) emitting downwards, hidden by axis-aligned rectangles
    ``occluders`` parallel to it at heights between each point and the light: the visible
    light is the light minus each occluder's projection from the point onto the light's
    plane (a rectangle), integrated with Lambert's formula by inclusion-exclusion over the
    projections' intersections (rectangles again).  Radiance units x steradians."""
    out = np.zeros(len(points))
    lx0, lx1, ly0, ly1, zl = light
    for i, (p, n) in enumerate(zip(np.asarray(points, float), np.asarray(normals, float),
                                   strict=True)):
        proj = []
        for ox0, ox1, oy0, oy1, zo in occluders:
            if not p[2] < zo < zl:
                raise ValueError(f"occluder at z={zo} is not between {p} and the light")
            k = (zl - p[2]) / (zo - p[2])
            proj.append((p[0] + k * (ox0 - p[0]), p[0] + k * (ox1 - p[0]),
                         p[1] + k * (oy0 - p[1]), p[1] + k * (oy1 - p[1])))
        e = _rect_irradiance(p, n, light, radiance)
        for m in range(1, len(proj) + 1):
            for combo in itertools.combinations(proj, m):
                x0 = max([lx0] + [c[0] for c in combo])
                x1 = min([lx1] + [c[1] for c in combo])
                y0 = max([ly0] + [c[2] for c in combo])
                y1 = min([ly1] + [c[3] for c in combo])
                e += (-1) ** m * _rect_irradiance(p, n, (x0, x1, y0, y1, zl), radiance)
        out[i] = max(e, 0.0)
    return out


def embree_truth(scene: Scene, points: np.ndarray, normals: np.ndarray, samples: int = 4096,
                 passes: int = 4, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """The shadow-ray reference's irradiance (K,) summed over the scene's lights, and its
    standard error (K,), radiance units x steradians."""
    from ..reference import reference

    ref = reference(scene, points, normals, samples=samples, passes=passes, seed=seed)
    return (ref.irradiance[..., 0].sum(axis=1),
            np.sqrt((ref.irradiance_stderr[..., 0] ** 2).sum(axis=1)))
