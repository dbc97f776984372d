"""The stability suite: where each method of ``softocc.sample`` fails, and what it does there.

    python tools/stability.py [--out out/stability] [--quick] [--docs]

Each sweep moves one thing through a place where some method breaks, with small
programmatic scenes (global mode), and compares every method configuration (``CONFIGS``:
dicts of ``sample()`` keyword arguments with a label) against an independent truth:
Lambert's analytic formula for an unoccluded polygon light, the exact irradiance of a
rectangular light partly hidden by rectangles parallel to it (the visible part is the
light minus the occluders' projections from the receiver, each a rectangle), or the
Embree shadow-ray reference (``softocc.reference``, its standard error reported).

Per sweep point the receivers are a small patch of K probe vertices (a grid a few pixels
wide, so that the probes fall differently on the query's pixels).  For each method:

- ``error``: mean over the probes of |E - E_true| / E_norm, with E_norm = the probe's
  analytic unshadowed irradiance (so the error reads as a visibility error; 1 = the
  whole light lost), floored at 1e-6 of the sweep's peak unshadowed irradiance;
- ``jitter``: the standard deviation over the probes of (E - E_true) / E_norm: how much
  the answer jumps between neighbouring vertices that should agree;
- ``missed``: the fraction of lit probes whose query counted no light fragment at all
  (unoccluded = 0, so E = 0); ``skips``: lit probes the light tests of stages 5-7 drop
  (the light's whole box behind the vertex's plane); ``culls``: lit probes whose object
  stage 3 culls (outside the light's 180 - C frustum);
- ``fallbacks`` (lq5's pairs of the probes sent to hq), ``clamped`` (hq frusta that
  cannot hold the light's box, clamped to 180 - C) and ``warnings`` from ``sample()``;
- a point *fails* for a method when its error exceeds ``FAIL`` or a lit probe got no
  light (missed, skipped or culled).

The flicker sweep compares frame-to-frame changes instead: ``error`` there is the mean
|dE - dE_true| / E_norm over probes and frames, ``jitter`` the rms of dE / rms of dE_true
(1 = the change is as large as the true one; above 1 the lighting pops).

Writes ``stability.csv``, ``stability.md`` and ``stability.png`` into ``--out``;
``--docs`` also writes ``docs/stability.md`` and ``docs/stability.png``.
"""

from __future__ import annotations

import argparse
import csv
import inspect
import itertools
import shutil
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from softocc.lighting import polygon_irradiance
from softocc.sampling import sample
from softocc.scene.model import Camera, Light, Object, Scene
from softocc.scene.primitives import build

ROOT = Path(__file__).resolve().parents[1]
FAIL = 0.1  # error (in units of the unshadowed irradiance) above which a method fails
C_DEG = 10.0

# Method configurations: sample() keyword arguments plus a label.  Those whose keywords
# (or resolution="auto") this softocc's sample() lacks are dropped by available_configs.
CONFIGS: list[dict] = [
    {"label": "hq R=8", "method": "hq", "resolution": 8},
    {"label": "hq R=32", "method": "hq", "resolution": 32},
    {"label": "lq R=256", "method": "lq", "resolution": 256},
    {"label": "lq5 R=32", "method": "lq5", "resolution": 32},
    {"label": "hq R=8 weighted", "method": "hq", "resolution": 8, "estimator": "weighted"},
    {"label": "hq R=32 weighted", "method": "hq", "resolution": 32, "estimator": "weighted"},
    {"label": "lq R=256 weighted", "method": "lq", "resolution": 256,
     "estimator": "weighted"},
    {"label": "hq R=8 weighted_ratio", "method": "hq", "resolution": 8,
     "estimator": "weighted_ratio"},
    {"label": "hq R=32 weighted_ratio", "method": "hq", "resolution": 32,
     "estimator": "weighted_ratio"},
    {"label": "hq auto tol=1e-2", "method": "hq", "resolution": "auto", "tolerance": 1e-2},
    {"label": "hq auto tol=1e-3 weighted_ratio", "method": "hq", "resolution": "auto",
     "tolerance": 1e-3, "estimator": "weighted_ratio"},
]
QUICK_CONFIGS: list[dict] = [
    {"label": "hq R=8", "method": "hq", "resolution": 8},
    {"label": "lq R=128", "method": "lq", "resolution": 128},
    {"label": "lq5 R=16", "method": "lq5", "resolution": 16},
    {"label": "hq R=8 weighted", "method": "hq", "resolution": 8, "estimator": "weighted"},
]


def available_configs(configs: list[dict]) -> list[dict]:
    """The configurations of ``configs`` that this softocc's ``sample()`` accepts: every
    keyword in its signature, and ``resolution="auto"`` only when it takes ``tolerance``."""
    params = inspect.signature(sample).parameters
    out = []
    for c in configs:
        kw = {k: v for k, v in c.items() if k != "label"}
        if not all(k in params for k in kw):
            continue
        if kw.get("resolution") == "auto" and "tolerance" not in params:
            continue
        out.append(c)
    return out


def kwargs(config: dict) -> dict:
    """A configuration's ``sample()`` keyword arguments (its label removed)."""
    return {k: v for k, v in config.items() if k != "label"}


# ---------------------------------------------------------------------------------------
# Scenes.


def _object(name: str, primitive: str, **params: object) -> Object:
    g = build(primitive, **params)
    return Object(name, g.positions, g.triangles, g.normals, g.uvs)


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
    from softocc.scene.primitives import frame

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
    from softocc.reference import reference

    ref = reference(scene, points, normals, samples=samples, passes=passes, seed=seed)
    return (ref.irradiance[..., 0].sum(axis=1),
            np.sqrt((ref.irradiance_stderr[..., 0] ** 2).sum(axis=1)))


# ---------------------------------------------------------------------------------------
# Sweeps.


@dataclass
class Case:
    """One sweep point: the scene of each frame (one frame except for flicker), the index
    of the probe object, and per frame and probe the true irradiance, its standard error
    (0 for analytic truths) and the analytic unshadowed irradiance, (F, K) each."""

    x: float
    scenes: list[Scene]
    probe: int
    truth: np.ndarray
    truth_stderr: np.ndarray
    unshadowed: np.ndarray

    @property
    def points(self) -> np.ndarray:
        """(K, 3) probe positions."""
        return np.asarray(self.scenes[0].objects[self.probe].positions)


@dataclass
class Sweep:
    """A sweep: its key, title, x axis (label and 'linear' / 'log'), truth source, cases,
    vertical marks (x, label) of predicted thresholds, and what the methods do there."""

    key: str
    title: str
    xlabel: str
    xscale: str
    truth: str
    cases: list[Case]
    marks: list[tuple[float, str]] = field(default_factory=list)
    note: str = ""
    c_deg: float = C_DEG


def _case(x: float, scenes: Scene | list[Scene], truth_fn: Callable[[Scene, np.ndarray,
          np.ndarray], tuple[np.ndarray, np.ndarray]]) -> Case:
    scenes = scenes if isinstance(scenes, list) else [scenes]
    probe = [o.name for o in scenes[0].objects].index("probe")
    t, s, u = [], [], []
    for scn in scenes:
        o = scn.objects[probe]
        e, err = truth_fn(scn, np.asarray(o.positions), np.asarray(o.normals))
        t.append(e)
        s.append(err)
        u.append(sum(lambert(np.asarray(o.positions), np.asarray(o.normals), lt)
                     for lt in scn.lights))
    return Case(float(x), scenes, probe, np.array(t), np.array(s), np.array(u))


def _lambert_truth(scn: Scene, p: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return sum(lambert(p, n, lt) for lt in scn.lights), np.zeros(len(p))


def _parallel(light: Rect, occ: list[Rect]) -> Callable:
    def fn(scn: Scene, p: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return parallel_truth(p, n, light, occ), np.zeros(len(p))
    return fn


def _embree(samples: int) -> Callable:
    def fn(scn: Scene, p: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return embree_truth(scn, p, n, samples=samples)
    return fn


CONE_C = 30.0


def cone_sweep(thetas: list[float], n: int = 4, c_deg: float = CONE_C) -> Sweep:
    """A 0.25-wide quad light 2 away from the probes, facing them, at angle theta
    (degrees) from their normal, moving in the x-z plane; sampled with C = ``c_deg`` (30:
    lq's cone then has a half angle of 75 degrees, well above the horizon, where the
    light, whose angular radius is about 5 degrees, would also cut the receiver's plane).
    It starts to leave the cone at about 70 degrees and is gone at about 80."""
    cases = []
    for th in thetas:
        t = np.radians(th)
        d = np.array([np.sin(t), 0.0, np.cos(t)])
        light = quad_light((0.25, 0.25), tuple(2.0 * d), tuple(-d))
        cases.append(_case(th, Scene((probe_patch((0, 0, 0), 0.05, n),), (light,)),
                           _lambert_truth))
    half = 90.0 - c_deg / 2
    return Sweep("cone", f"light leaving lq's 180 - C cone (C = {c_deg:g})", "angle of the "
                 "light from the normal (degrees)", "linear", "Lambert (exact, unoccluded)",
                 cases, [(half, "lq cone edge"), (45.0, "lq5 front/side edge")],
                 c_deg=c_deg, note="No occluder, so the ratio estimator is Lambert exactly "
                 "wherever the light is counted at all.  lq: exact while any light pixel is "
                 "inside its cone (partly outside still counts: counts / unoccluded = 1), "
                 "then nothing is counted and E = 0 (sample() warns: the light's centre "
                 "lies outside lq's view).  lq5: where no 90-degree "
                 "camera holds the light's box (around 45 degrees) the pair falls back to "
                 "hq.  hq near 90 degrees: the part of the light below the receiver's plane "
                 "is hidden from both counts by a horizon quad (it was clipped twice before: "
                 "by Lambert, and by the receiver's own surface in the occluded count only, "
                 "up to 17 % low), so hq is exact.  The weighted estimator counts whole "
                 "pixels at the light's edges: a few % at R = 32, up to 16 % at R = 8; "
                 "weighted_ratio cancels that against the unoccluded weighted sum.")


def grazing_sweep(heights: list[float], n: int = 4) -> Sweep:
    """Probes at distance h below the plane of a 1 x 1 light (height 2, facing down), 1.5
    to the side of its centre, normals tilted 45 degrees towards it: as h -> 0 the light
    is seen edge-on (a sliver of pixels) and its irradiance vanishes."""
    nrm = tuple(np.array([-1.0, 0.0, 1.0]) / np.sqrt(2))
    cases = []
    for h in heights:
        light = quad_light((1.0, 1.0), (0.0, 0.0, 2.0))
        size = min(0.05, 0.2 * h)
        cases.append(_case(h, Scene((probe_patch((1.5, 0, 2.0 - h), size, n, nrm),),
                                    (light,)), _lambert_truth))
    return Sweep("grazing", "vertex approaching the light's plane (grazing)", "distance of "
                 "the vertex below the light's plane", "log", "Lambert (exact, unoccluded)",
                 cases, note="hq's square frustum is fitted to the light's box, which is "
                 "flat, so the edge-on light is a sliver of rows: once it is thinner than a "
                 "row no fragment is counted and E = 0 (R = 8 from 0.1 below the plane). "
                 "Within about C / 2 of the light's plane (seen from the apex of its "
                 "180 - C stage-3 frustum) stage 3 culls the receivers: E = 0 for every "
                 "method.  The true irradiance there is small but not 0.")


def cut_sweep(heights: list[float], n: int = 4, samples: int = 0) -> Sweep:
    """A 1 x 1 light tilted 45 degrees, centred 0.8 to the side of the probes at height h
    above a 4 x 4 floor (the probes lie on it): it touches the floor at h = 0.35, cuts
    through it below, and its centre goes under the receivers' plane at h < 0 while part
    of it still lights them, until h = -0.35.  Truth: Lambert clipped to the hemisphere
    (the floor hides exactly the part below it); with ``samples`` > 0 Embree instead."""
    nrm = tuple(np.array([-1.0, 0.0, -1.0]) / np.sqrt(2))
    cases = []
    for h in heights:
        light = quad_light((1.0, 1.0), (0.8, 0.0, h), nrm)
        scn = Scene((plate("floor", (4, 4), (0, 0, 0), subdivisions=4),
                     probe_patch((0, 0, 0), 0.1, n)), (light,))
        cases.append(_case(h, scn, _embree(samples) if samples else _lambert_truth))
    return Sweep("cut", "light touching and cutting through the receiver", "height of the "
                 "light's centre above the receiver plane", "linear",
                 f"Embree ({samples} samples x 4 passes)" if samples else
                 "Lambert clipped to the hemisphere (exact)", cases,
                 [(0.5 * np.sin(np.pi / 4), "touches"), (0.0, "centre in the plane")],
                 note="Every ratio method is exact while any of the light is above the "
                 "receivers' plane: the light test keeps a pair while any corner of the "
                 "light's box is in front of the vertex (the seed's test of the centre "
                 "dropped it from h = 0 although part of the light lit the receivers until "
                 "-0.35), hq and lq5 (which falls back to hq here) hide the part below the "
                 "plane from both counts with a horizon quad (the double clip of the cone "
                 "sweep made them up to 21 % low before), and lq's 170-degree view along the "
                 "normal cannot see below the plane at all.  Wholly under the plane the pair "
                 "is skipped: E = 0, the truth.")


def touch_sweep(heights: list[float], n: int = 4) -> Sweep:
    """A 1 x 1 light facing down at height h over the probes (their centre under its
    centre), with a 0.1 x 1 plate at h / 2 whose shadow covers the light's strip
    0.2 < x < 0.4: as h -> 0 the light's corners leave hq's widest view (180 - C: it
    clamps below h = 0.062) and the shadowed strip leaves it below h = 0.017; below the
    query's near plane (1e-4 x the scene diagonal) the light itself is clipped away."""
    cases = []
    for h in heights:
        scn = Scene((probe_patch((0, 0, 0), 0.2 * h, n),
                     plate("plate", (0.1, 1.0), (0.15, 0, h / 2))),
                    (quad_light((1, 1), (0, 0, h)),))
        cases.append(_case(h, scn, _parallel((-0.5, 0.5, -0.5, 0.5, h),
                                             [(0.1, 0.2, -0.5, 0.5, h / 2)])))
    diag = float(np.linalg.norm(np.subtract(*cases[0].scenes[0].bounds[::-1])))
    tan = np.tan(np.radians(90 - C_DEG / 2))
    return Sweep("touch", "light lowered onto the receiver (parallel to it)", "height of "
                 "the light above the receiver", "log", "exact (parallel plate occluder)",
                 cases, [(np.sqrt(0.5) / tan, "hq clamps"), (0.2 / tan, "shadow leaves view"),
                         (1.1e-4 * diag, "offset + near plane")],
                 note="The ratio estimator weighs the visible light by its image-plane "
                 "footprint (here: by area), the truth by cos^2 / r^2, so a shadow away from "
                 "the vertex's normal costs too much: 10-20 % at h = 0.1-0.03 for every "
                 "ratio method.  Below h = 0.06 hq clamps its frustum to 180 - C, which "
                 "drops the outer light from both counts (harmless: little irradiance comes "
                 "from there).  Nearer than the near plane the light is clipped away: "
                 "E = 0; resolution='auto' knows the answer without drawing there.  The "
                 "weighted estimator is right at R = 32 but 53 % low at R = 8 in the "
                 "clamped 170-degree view (pixels 20 degrees wide).")


def plate_gap_sweep(gaps: list[float], n: int = 4) -> Sweep:
    """A 1 x 1 occluding plate at height ``gap`` over the probes (under its centre), a
    1 x 1 light at height 2: the probes are in full shadow for every gap > 0 (exact), but
    an occluder nearer than the query's offset eye (1e-5 x the scene diagonal along the
    normal) or its near plane (1e-4 x the diagonal) is not drawn."""
    cases = []
    for g in gaps:
        scn = Scene((probe_patch((0, 0, 0), 0.1, n), plate("plate", (1, 1), (0, 0, g))),
                    (quad_light((1, 1), (0, 0, 2)),))
        cases.append(_case(g, scn, _parallel((-0.5, 0.5, -0.5, 0.5, 2.0),
                                             [(-0.5, 0.5, -0.5, 0.5, g)])))
    diag = float(np.linalg.norm(np.subtract(*cases[0].scenes[0].bounds[::-1])))
    return Sweep("gap", "occluder touching the receiver: plate at a small gap above it",
                 "gap between plate and receiver", "log",
                 "exact (parallel plate: full shadow)", cases,
                 [(1e-5 * diag, "eye offset"), (1.1e-4 * diag, "offset + near plane")],
                 note="An occluder nearer to the receiver than the query's eye offset "
                 "(1e-5 x the scene diagonal) plus its near plane (1e-4 x) is not drawn: the "
                 "receiver is fully lit (error 1) instead of fully dark; a coplanar occluder "
                 "(a depth tie) likewise casts no shadow.  Beyond it every method is exact.")


def contact_sweep(distances: list[float], n: int = 3, samples: int = 4096) -> Sweep:
    """A 0.5 box standing on a 4 x 4 floor (its bottom face coplanar with the floor: a
    depth tie), probes on the floor at distance d from its wall, a 1 x 1 light at height
    2 over the wall: the contact shadow.  Truth: Embree."""
    cases = []
    for d in distances:
        scn = Scene((plate("floor", (4, 4), (0, 0, 0), subdivisions=4),
                     box("box", (0.5, 0.5, 0.5), (0.25, 0, 0.25)),
                     probe_patch((-d, 0, 0), 0.5 * d, n)), (quad_light((1, 1), (0, 0, 2)),))
        cases.append(_case(d, scn, _embree(samples)))
    diag = float(np.linalg.norm(np.subtract(*cases[0].scenes[0].bounds[::-1])))
    return Sweep("contact", "contact shadow at the foot of a box on the floor",
                 "distance from the box's wall", "log",
                 f"Embree ({samples} samples x 4 passes)", cases,
                 [(1e-4 * diag, "near plane")], note="The wall is vertical: the near plane "
                 "clips only the bit of it nearest the vertex, and the rest still blocks, so "
                 "contact shadows stay right down to 1e-4 from the wall; the bottom face "
                 "coplanar with the floor changes nothing.")


def _half_plane_scene(size: float, probe_size: float, n: int) -> tuple[Scene, Callable]:
    """A ``size`` light at height 2 over the probes, half hidden by a plate at height 1
    covering x < 0: the probes' visibility runs from about 3/4 to 1/4 across the patch."""
    scn = Scene((probe_patch((0, 0, 0), probe_size, n), plate("plate", (2, 2), (-1, 0, 1))),
                (quad_light((size, size), (0, 0, 2)),))
    h = size / 2
    return scn, _parallel((-h, h, -h, h, 2.0), [(-2.0, 0.0, -1.0, 1.0, 1.0)])


def subpixel_sweep(sizes: list[float], n: int = 4) -> Sweep:
    """The half-covered light of ``_half_plane_scene`` shrinking from 1 to sub-pixel size
    (probe patch half the light's size).  lq's 170-degree view has pixels 0.089 wide on a
    unit-distance tangent plane at R = 256 (0.18 wide at height 2), lq5's 0.0625 at R = 32;
    hq fits its frustum to the light, so the light always fills it."""
    cases = []
    for a in sizes:
        scn, fn = _half_plane_scene(a, a / 2, n)
        cases.append(_case(a, scn, fn))
    px = 2 * 2 * np.tan(np.radians(90 - C_DEG / 2)) / 256
    return Sweep("subpixel", "light shrinking to a sub-pixel footprint", "light size (at "
                 "distance 2)", "log", "exact (parallel half-plane occluder)", cases,
                 [(px, "lq R=256 pixel"), (2 * 2 / 32, "lq5 R=32 pixel")],
                 note="hq's frustum is fitted to the light, which fills all R x R pixels at "
                 "any size.  lq and lq5 see it through fixed pixels: below about a pixel the "
                 "light's counts are 0 or 1, visibility 0 or 1, and mostly the light is not "
                 "counted at all (E = 0; sample() warns, for lq with the R it needs).")


def scale_sweep(scales: list[float], n: int = 4) -> Sweep:
    """The half-covered 0.5 light, the whole scene scaled by s (irradiance is scale
    invariant: every method should give the same answer at every s)."""
    cases = []
    for s in scales:
        scn, _ = _half_plane_scene(0.5, 0.25, n)
        scn = transformed(scn, s)
        h = 0.25 * s
        cases.append(_case(s, scn, _parallel((-h, h, -h, h, 2.0 * s),
                                             [(-2.0 * s, 0.0, -s, s, s)])))
    return Sweep("scale", "scene scale 1e-3 ... 1e4 units", "scene scale factor", "log",
                 "exact (parallel half-plane occluder)", cases, note="Every epsilon is "
                 "relative to the scene's diagonal, and a scene about the origin keeps its "
                 "float32 precision: the errors are the same at every scale.")


def offset_sweep(offsets: list[float], n: int = 4) -> Sweep:
    """The half-covered 0.5 light at scale 1, moved by (t, t, 0) from the origin: float32
    transforms lose the scene's detail once t is about 1e4 times its size."""
    cases = []
    for t in offsets:
        scn, _ = _half_plane_scene(0.5, 0.25, n)
        scn = transformed(scn, 1.0, (t, t, 0.0))
        cases.append(_case(t, scn, _parallel((t - 0.25, t + 0.25, t - 0.25, t + 0.25, 2.0),
                                             [(t - 2.0, t, t - 1.0, t + 1.0, 1.0)])))
    return Sweep("offset", "scene far from the origin (float32 transforms)",
                 "distance from the origin (scene size about 3)", "log",
                 "exact (parallel half-plane occluder)", cases, note="Fixed: the query meshes "
                 "are made relative to the scene's centre (in float64, before the float32 "
                 "cast) and hq's far plane lies at twice the light's depth.  Before, hq put "
                 "the light within about 4e-6 of depth 1 and float32 rounding of the "
                 "world-space mvp pushed light fragments past the cleared depth: fragments "
                 "were lost from 1e3 (300 x the scene's size), whole lights from 1e4.  Now "
                 "every method gives the same answer at every offset.")


def thin_sweep(widths: list[float], n: int = 4) -> Sweep:
    """A strip of width w (4 long) at height 1 between the probes and a 1 x 1 light at
    height 2: its shadow on the light is 2w wide, thinner than one of hq's pixels (1 / R
    of the light) for w < 1 / (2 R)."""
    cases = []
    for w in widths:
        scn = Scene((probe_patch((0, 0, 0), 0.25, n), plate("strip", (w, 4.0), (0, 0, 1))),
                    (quad_light((1, 1), (0, 0, 2)),))
        cases.append(_case(w, scn, _parallel((-0.5, 0.5, -0.5, 0.5, 2.0),
                                             [(-w / 2, w / 2, -2.0, 2.0, 1.0)])))
    return Sweep("thin", "occluder thinner than a query pixel", "strip width", "log",
                 "exact (parallel strip)", cases, [(1 / 16, "hq R=8 pixel"),
                                                   (1 / 64, "hq R=32 pixel")],
                 note="A strip thinner than a pixel is hit or missed by the pixel centres: "
                 "it removes a whole column of the light or nothing, so the error and the "
                 "jitter between neighbouring vertices are about 1 / (2 R) of the light "
                 "whatever the width, and shrink only as the strip's shadow does.")


def flicker_sweep(steps: list[float], frames: int = 4, n: int = 4) -> Sweep:
    """The half-covered 1 x 1 light moving by ``step`` along x per frame (``frames``
    frames; probes across the penumbra): the change of each probe's irradiance from frame
    to frame against the exact change."""
    cases = []
    for s in steps:
        scenes = []
        for f in range(frames):
            scn, _ = _half_plane_scene(1.0, 0.2, n)
            probe, occ = scn.objects
            light = transformed(Scene((probe,), scn.lights), 1.0, (f * s, 0, 0)).lights[0]
            scenes.append(Scene((probe, occ), (light,)))

        def fn(scn: Scene, p: np.ndarray, nn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            b = scn.lights[0].bounds
            return parallel_truth(p, nn, (b[0, 0], b[1, 0], b[0, 1], b[1, 1], 2.0),
                                  [(-2.0, 0.0, -1.0, 1.0, 1.0)]), np.zeros(len(p))
        cases.append(_case(s, scenes, fn))
    return Sweep("flicker", "light moving by tiny steps from frame to frame", "light step "
                 "per frame (light size 1)", "log", "exact frame-to-frame change", cases,
                 [(1 / 32, "hq R=32 pixel"), (1 / 8, "hq R=8 pixel")],
                 note="The shadow edge here is aligned with the pixel columns (the worst "
                 "case): counts change by whole columns.  For steps below a pixel most "
                 "frames change nothing (rms ratio << 1) and some jump by 1 / R (ratio >> "
                 "1: popping); only steps of several pixels give the true change (ratio ~ "
                 "1).  lq R=256 weighted does not change at all for steps below 1e-3.")


def camera_flicker(configs: list[dict], steps: int = 3, delta: float = 1e-3,
                   ) -> dict[str, float]:
    """Perspective mode, the camera moved by ``delta`` per frame (``steps`` frames) over
    a floor with a box and a light: per configuration the largest change of irradiance
    of a vertex sampled in two consecutive frames (its true change is 0: a vertex's
    queries do not depend on the camera)."""
    floor = plate("floor", (4, 4), (0, 0, 0), subdivisions=6)
    blk = box("box", (0.8, 0.8, 0.5), (0.3, 0.2, 0.8))
    light = quad_light((1, 1), (0, 0, 2.5))
    out = {}
    for c in configs:
        prev = None
        worst = 0.0
        for f in range(steps):
            cam = Camera(eye=(0.0, -5.0 + f * delta, 3.0), target=(0.0, 0.0, 0.0),
                         size=(32, 24))
            r = sample(Scene((floor, blk), (light,), cam), mode="perspective", **kwargs(c))
            rows = np.concatenate(r.object_vertices)
            key = {tuple(np.r_[r.positions[i], r.normals[i]]): r.irradiance[i, :, 0].sum()
                   for i in rows if r.sampled[i]}
            if prev is not None:
                common = key.keys() & prev.keys()
                worst = max([worst] + [abs(key[k] - prev[k]) for k in common])
            prev = key
        out[c["label"]] = worst
    return out


def sweeps(quick: bool = False) -> list[Sweep]:
    """Every sweep, with small parameter sets when ``quick``."""
    n = 2 if quick else 4
    if quick:
        return [
            cone_sweep([30.0, 60.0, 84.0, 88.0], n),
            grazing_sweep([1.0, 0.01], n),
            cut_sweep([0.6, 0.2, -0.1], n),
            touch_sweep([0.3, 1e-5], n),
            plate_gap_sweep([1e-6, 1e-2], n),
            contact_sweep([0.1, 1e-4], 2, samples=256),
            subpixel_sweep([1.0, 0.01], n),
            scale_sweep([1e-3, 1e4], n),
            offset_sweep([0.0, 1e5], n),
            thin_sweep([0.1, 0.003], n),
            flicker_sweep([0.003], 3, n),
        ]
    return [
        cone_sweep([0.0, 20.0, 40.0, 45.0, 50.0, 60.0, 70.0, 80.0, 82.0, 83.0, 84.0, 85.0,
                    86.0, 87.0, 88.0], n),
        grazing_sweep([1.0, 0.3, 0.1, 0.03, 0.01, 3e-3, 1e-3, 3e-4, 1e-4], n),
        cut_sweep([1.0, 0.6, 0.4, 0.35, 0.3, 0.2, 0.1, 0.05, 0.01, -0.01, -0.05, -0.1, -0.2,
                   -0.3], n),
        touch_sweep([1.0, 0.3, 0.1, 0.03, 0.01, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5], n),
        plate_gap_sweep([1e-7, 1e-6, 1e-5, 3e-5, 1e-4, 3e-4, 1e-3, 1e-2, 0.1, 0.5], n),
        contact_sweep([0.3, 0.1, 0.03, 0.01, 3e-3, 1e-3, 3e-4, 1e-4], 3),
        subpixel_sweep([1.0, 0.5, 0.3, 0.2, 0.1, 0.05, 0.03, 0.01, 3e-3, 1e-3], n),
        scale_sweep([1e-3, 1e-2, 0.1, 1.0, 10.0, 100.0, 1e3, 1e4], n),
        offset_sweep([0.0, 10.0, 100.0, 1e3, 1e4, 3e4, 1e5, 1e6], n),
        thin_sweep([0.3, 0.1, 0.05, 0.03, 0.02, 0.01, 0.005, 3e-3, 1e-3], n),
        flicker_sweep([1e-4, 1e-3, 3e-3, 0.01, 0.03, 0.1], 8, n),
    ]


# ---------------------------------------------------------------------------------------
# Running and measuring.


@dataclass
class Run:
    """One configuration over one sweep: per case and frame, (n, F, K) arrays of the
    probes' irradiance (summed over lights), counts and unoccluded counts, and per case
    (n,) the probes' lq5 pairs sent to hq, their hq frusta clamped to the widest view,
    warnings, non-finite values anywhere in the result, and the seconds taken; then the
    metrics (n,) (see the module docstring)."""

    label: str
    E: np.ndarray
    counts: np.ndarray
    unoccluded: np.ndarray
    skipped: np.ndarray
    culled: np.ndarray
    fallbacks: np.ndarray
    clamped: np.ndarray
    warned: list[list[str]]
    nonfinite: np.ndarray
    seconds: float
    error: np.ndarray = field(default_factory=lambda: np.zeros(0))
    bias: np.ndarray = field(default_factory=lambda: np.zeros(0))
    jitter: np.ndarray = field(default_factory=lambda: np.zeros(0))
    missed: np.ndarray = field(default_factory=lambda: np.zeros(0))
    skips: np.ndarray = field(default_factory=lambda: np.zeros(0))
    culls: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def fails(self) -> np.ndarray:
        """(n,) bool: the error exceeds FAIL, or a lit probe got no light (its query
        counted no light fragment, or the light tests or stage 3 dropped it)."""
        return (self.error > FAIL) | (self.missed > 0) | (self.skips > 0) | (self.culls > 0)


def _nonfinite(r: object) -> int:
    bad = 0
    for name in ("counts", "unoccluded", "visibility", "irradiance", "unshadowed", "weighted",
                 "weighted_unoccluded"):
        a = getattr(r, name, None)
        if a is not None:
            bad += int((~np.isfinite(np.asarray(a, dtype=np.float64))).sum())
    return bad


def hq_clamped(scene: Scene, points: np.ndarray, normals: np.ndarray,
               c_deg: float = C_DEG) -> int:
    """How many (point, light) hq frusta cannot contain the light's bounding box and are
    clamped to the widest view (180 - C): a corner at or behind the near plane, or wider.
    Diagnostic only: it rebuilds the frusta as sample() does (eye 1e-5 x the scene's
    diagonal along the normal, near plane 1e-4 x the diagonal)."""
    from softocc.geometry import box_corners, fit_frusta

    diag = float(np.linalg.norm(np.subtract(*scene.bounds[::-1])))
    eyes = points + normals * (1e-5 * diag)
    near = np.full(len(points), 1e-4 * diag)
    total = 0
    for lt in scene.lights:
        corners = np.repeat(box_corners(lt.bounds)[None], len(points), axis=0)
        centre = np.repeat(np.asarray(lt.center, dtype=np.float64)[None], len(points), axis=0)
        front = np.einsum("ij,ij->i", centre - points, normals) > 0
        _, _, clamped = fit_frusta(eyes, centre, corners, near,
                                   float(np.tan(np.radians(90.0 - c_deg / 2))))
        total += int((clamped & front).sum())
    return total


def run_sweep(sweep: Sweep, config: dict) -> Run:
    """Sample every case of ``sweep`` with ``config`` and measure it against the truth."""
    n = len(sweep.cases)
    F, K = sweep.cases[0].truth.shape
    E = np.zeros((n, F, K))
    cnt, unocc = np.zeros((n, F, K), np.int64), np.zeros((n, F, K), np.int64)
    skipped, culled = np.zeros((n, F, K), bool), np.zeros((n, F), bool)
    fb, cl, bad = np.zeros(n, np.int64), np.zeros(n, np.int64), np.zeros(n, np.int64)
    warned: list[list[str]] = []
    kw = kwargs(config)
    t = time.perf_counter()
    for i, case in enumerate(sweep.cases):
        msgs = []
        for f, scn in enumerate(case.scenes):
            with warnings.catch_warnings(record=True) as w:
                warnings.simplefilter("always")
                r = sample(scn, mode="global", c_deg=sweep.c_deg, **kw)
            msgs += [str(m.message) for m in w]
            rows = r.object_vertices[case.probe]
            E[i, f] = r.irradiance[rows, :, 0].sum(axis=1)
            cnt[i, f] = r.counts[rows].sum(axis=1)
            unocc[i, f] = r.unoccluded[rows].sum(axis=1)
            # Stage 3 (light frusta) culled the probes, or the light tests of stages 5-7
            # skipped the pair: no unshadowed irradiance either way.
            culled[i, f] = r.culled_by[case.probe] == 3
            skipped[i, f] = (r.unshadowed[rows, :, 0].sum(axis=1) == 0) & ~culled[i, f]
            bad[i] += _nonfinite(r)
            probe = scn.objects[case.probe]
            if kw.get("method") == "lq5":
                # Fallbacks of the probes alone (the scene's other vertices fall back too).
                alone = sample(Scene((probe,), scn.lights), mode="global", c_deg=sweep.c_deg,
                               **kw)
                fb[i] += alone.stats["5-7 per vertex"].get("hq fallbacks", 0)
            if kw.get("method", "hq") == "hq":
                cl[i] += hq_clamped(scn, np.asarray(probe.positions),
                                    np.asarray(probe.normals), sweep.c_deg)
        warned.append(msgs)
    run = Run(config["label"], E, cnt, unocc, skipped, culled, fb, cl, warned, bad,
              time.perf_counter() - t)
    measure(sweep, run)
    return run


def measure(sweep: Sweep, run: Run) -> None:
    """Fill ``run``'s metrics against ``sweep``'s truths (see the module docstring)."""
    un = np.array([c.unshadowed for c in sweep.cases])  # (n, F, K)
    truth = np.array([c.truth for c in sweep.cases])
    norm = np.maximum(un, 1e-6 * un.max())
    lit = truth > 1e-6 * norm.max()
    # A query that counted no light fragment (resolution="auto" also leaves the counts at
    # 0 where it knows the answer without drawing, but then E is not 0).
    gone = (run.unoccluded == 0) & (run.E == 0) & lit
    run.culls = (gone & run.culled[..., None]).mean(axis=(1, 2))
    run.skips = (gone & run.skipped).mean(axis=(1, 2))
    run.missed = (gone & ~run.skipped & ~run.culled[..., None]).mean(axis=(1, 2))
    if truth.shape[1] > 1:  # flicker: frame-to-frame changes
        d_m, d_t = np.diff(run.E, axis=1), np.diff(truth, axis=1)
        nrm = norm[:, 1:]
        run.error = (np.abs(d_m - d_t) / nrm).mean(axis=(1, 2))
        run.bias = ((d_m - d_t) / nrm).mean(axis=(1, 2))
        rms_t = np.sqrt((d_t ** 2).mean(axis=(1, 2)))
        run.jitter = np.sqrt((d_m ** 2).mean(axis=(1, 2))) / np.maximum(rms_t, 1e-300)
        return
    rel = (run.E - truth) / norm
    run.error = np.abs(rel).mean(axis=(1, 2))
    run.bias = rel.mean(axis=(1, 2))
    run.jitter = rel.std(axis=(1, 2))


# ---------------------------------------------------------------------------------------
# Reporting.


def _ranges(xs: np.ndarray, mask: np.ndarray) -> str:
    """The x values where ``mask`` holds, as contiguous runs 'a..b' (in sweep order)."""
    if not mask.any():
        return "none"
    out, start = [], None
    for i, m in enumerate(mask):
        if m and start is None:
            start = i
        if start is not None and (not m or i == len(mask) - 1):
            end = i if m else i - 1
            a, b = xs[start], xs[end]
            out.append(f"{a:g}" if start == end else f"{a:g}..{b:g}")
            start = None
    return ", ".join(out)


def behaviour(sweep: Sweep, run: Run) -> str:
    """What the method does where it fails (measured): misses, fallbacks, warnings, the
    sign of its error there."""
    xs = np.array([c.x for c in sweep.cases])
    bits = []
    if run.culls.any():
        bits.append("stage 3 culls the receivers (outside the light's 180 - C frustum; "
                    f"E = 0) at {_ranges(xs, run.culls > 0)}")
    if run.skips.any():
        bits.append("skips the light (its whole box behind the vertex's plane; E = 0) at "
                    f"{_ranges(xs, run.skips > 0)}")
    if run.missed.any():
        bits.append(f"counts no light fragment (E = 0) at {_ranges(xs, run.missed > 0)}")
    if run.fallbacks.any():
        bits.append(f"falls back to hq at {_ranges(xs, run.fallbacks > 0)}")
    if run.clamped.any():
        bits.append(f"clamps the frustum to 180 - C at {_ranges(xs, run.clamped > 0)}")
    nw = sum(len(w) for w in run.warned)
    if nw:
        first = next(m for w in run.warned for m in w)
        bits.append(f"{nw} warning(s), e.g. {first[:80]!r}")
    f = run.fails & (run.missed == 0) & (run.skips == 0) & (run.culls == 0)
    if f.any():
        under = f & (run.bias < 0)
        over = f & (run.bias > 0)
        if under.any():
            bits.append(f"underestimates at {_ranges(xs, under)}")
        if over.any():
            bits.append(f"overestimates at {_ranges(xs, over)}")
    if not run.fails.any():
        bits.append("never fails" + (" (no warning)" if not nw else ""))
    elif not nw:
        bits.append("no warning")
    return "; ".join(bits)


def markdown(results: list[tuple[Sweep, list[Run]]], camera: dict[str, float],
             header: str) -> str:
    """The report: a summary table per sweep and its error / jitter by sweep point."""
    lines = [header, ""]
    for sw, runs in results:
        xs = np.array([c.x for c in sw.cases])
        se = max(float((np.array([c.truth_stderr for c in sw.cases])
                        / np.maximum(np.array([c.unshadowed for c in sw.cases]), 1e-300)).max()),
                 0.0)
        lines += [f"## {sw.title}", "", f"x = {sw.xlabel}; truth: {sw.truth}"
                  + (f" (largest stderr / unshadowed: {se:.1e})" if se > 0 else "")
                  + f"; {sw.cases[0].truth.shape[1]} probes per point.", ""]
        if sw.note:
            lines += [sw.note, ""]
        flick = sw.key == "flicker"
        lines += ["| method | worst error where valid | failure region (error > "
                  f"{FAIL:g} or missed) | behaviour there |", "|---|---:|---|---|"]
        for r in runs:
            ok = ~r.fails
            worst = f"{r.error[ok].max():.2e}" if ok.any() else "-"
            lines.append(f"| {r.label} | {worst} | {_ranges(xs, r.fails)} | "
                         f"{behaviour(sw, r)} |")
        lines += ["", ("error (mean |dE - dE_true| per frame) / rms dE over rms dE_true, "
                       "in units of the unshadowed irradiance" if flick else
                       "error / jitter (std over probes), in units of the unshadowed "
                       "irradiance") + "; `!` = fails:", "",
                  "| x | " + ("true rms dE | " if flick else "")
                  + " | ".join(r.label for r in runs) + " |",
                  "|---:|" + "---:|" * (len(runs) + flick)]
        for i, x in enumerate(xs):
            cells = [f"{r.error[i]:.1e} / {r.jitter[i]:.1e}{' !' if r.fails[i] else ''}"
                     for r in runs]
            if flick:
                c = sw.cases[i]
                d = np.diff(c.truth, axis=0) / np.maximum(c.unshadowed[1:], 1e-300)
                cells.insert(0, f"{np.sqrt((d ** 2).mean()):.1e}")
            lines.append(f"| {x:g} | " + " | ".join(cells) + " |")
        lines.append("")
    if camera:
        lines += ["## camera moving by 1e-3 per frame (perspective mode)", "",
                  "Largest change of a vertex's irradiance between consecutive frames "
                  "(true change: 0):", "", "| method | largest change |", "|---|---:|"]
        lines += [f"| {k} | {v:.1e} |" for k, v in camera.items()]
        lines.append("")
    return "\n".join(lines)


def chart(results: list[tuple[Sweep, list[Run]]], path: Path) -> None:
    """Error against the sweep parameter, one panel per sweep, failing points crossed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = 4
    rows = -(-len(results) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.3 * rows), squeeze=False)
    labels = list(dict.fromkeys(r.label for _, runs in results for r in runs))
    color = {lab: f"C{i % 10}" for i, lab in enumerate(labels)}
    for ax, (sw, runs) in zip(axes.ravel(), results, strict=False):
        xs = np.array([c.x for c in sw.cases])
        for r in runs:
            y = np.maximum(r.error, 1e-7)
            ax.plot(xs, y, "-", color=color[r.label], lw=1, label=r.label)
            ok = ~r.fails
            ax.scatter(xs[ok], y[ok], s=10, color=color[r.label])
            ax.scatter(xs[~ok], y[~ok], s=28, marker="x", color=color[r.label])
        for x, lab in sw.marks:
            ax.axvline(x, color="0.5", ls=":", lw=0.8)
            ax.annotate(lab, (x, 0.98), xycoords=("data", "axes fraction"), fontsize=6,
                        rotation=90, va="top", ha="right", color="0.35")
        ax.axhline(FAIL, color="r", lw=0.6, ls="--")
        ax.set_xscale(sw.xscale)
        ax.set_yscale("log")
        ax.set_ylim(5e-8, 3)
        ax.set_title(sw.title, fontsize=8)
        ax.set_xlabel(sw.xlabel, fontsize=7)
        ax.tick_params(labelsize=6)
    for ax in axes.ravel()[len(results):]:
        ax.axis("off")
    axes[0, 0].set_ylabel("error (x unshadowed E)", fontsize=7)
    handles, labs = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labs, loc="lower right", fontsize=7, ncol=2)
    fig.suptitle(f"softocc stability sweeps: error against each method's breaking parameter "
                 f"(x = fails: error > {FAIL:g} or no light fragment; red line = {FAIL:g}; "
                 f"1e-7 = exact)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run_all(quick: bool = False, configs: list[dict] | None = None,
            only: list[str] | None = None) -> tuple[list[tuple[Sweep, list[Run]]],
                                                    dict[str, float]]:
    """Run every sweep (or the keys in ``only``) with every available configuration;
    returns the (sweep, runs) pairs and the camera-flicker result."""
    configs = available_configs(configs or (QUICK_CONFIGS if quick else CONFIGS))
    results = []
    for sw in sweeps(quick):
        if only and sw.key not in only:
            continue
        results.append((sw, [run_sweep(sw, c) for c in configs]))
    camera = {} if only and "camera" not in only else camera_flicker(configs)
    return results, camera


def main(argv: list[str] | None = None) -> None:
    """Run the sweeps and write the CSV, the markdown report and the chart."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/stability")
    ap.add_argument("--quick", action="store_true", help="few points and methods (a smoke run)")
    ap.add_argument("--docs", action="store_true",
                    help="also write docs/stability.md and docs/stability.png")
    ap.add_argument("--only", nargs="*", help="sweep keys to run (and 'camera')")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    sample(Scene((probe_patch((0, 0, 0), 0.1, 1),), (quad_light((1, 1), (0, 0, 2)),)),
           mode="global")  # compile before timing anything
    t = time.perf_counter()
    results, camera = run_all(args.quick, only=args.only)
    took = time.perf_counter() - t
    with open(out / "stability.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["sweep", "x", "method", "error", "bias", "jitter", "missed", "fails",
                    "fallbacks", "warnings", "nonfinite"])
        for sw, runs in results:
            for r in runs:
                for i, c in enumerate(sw.cases):
                    w.writerow([sw.key, c.x, r.label, r.error[i], r.bias[i], r.jitter[i],
                                r.missed[i], bool(r.fails[i]), r.fallbacks[i],
                                len(r.warned[i]), r.nonfinite[i]])
    labels = [r.label for r in results[0][1]] if results else []
    header = ("# Stability: where each method fails\n\nGenerated by `python tools/"
              f"stability.py{' --quick' if args.quick else ''}{' --docs' if args.docs else ''}`"
              f" ({took:.0f} s on this machine); methods: {', '.join(labels)}; C = {C_DEG:g}; "
              "global mode.  Error = mean |E - E_true| over the probes in units of their "
              "unshadowed irradiance (1 = the light lost); jitter = its "
              "standard deviation over the probes; a point fails above "
              f"{FAIL:g} or when a lit probe got no light at all.  The "
              "definitions, scenes and truths are in the docstrings of tools/stability.py.\n\n"
              "![error against each sweep's parameter](stability.png)")
    text = markdown(results, camera, header)
    (out / "stability.md").write_text(text)
    chart(results, out / "stability.png")
    if args.docs:
        (ROOT / "docs").mkdir(parents=True, exist_ok=True)
        (ROOT / "docs" / "stability.md").write_text(text)
        shutil.copyfile(out / "stability.png", ROOT / "docs" / "stability.png")
    print(text)
    print(f"wrote {out / 'stability.csv'}, {out / 'stability.md'}, {out / 'stability.png'}")


if __name__ == "__main__":
    main()
