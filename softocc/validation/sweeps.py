"""The stability sweeps: each moves one thing through a place where some method breaks."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..scene.model import Scene
from .scenes import (
    Rect,
    box,
    embree_truth,
    lambert,
    parallel_truth,
    plate,
    probe_patch,
    quad_light,
    transformed,
)

C_DEG = 10.0  # the C of sample() the sweeps run with, unless a sweep sets its own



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
                 "light's box is in front of the vertex (the original design's test of the centre "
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


def flicker_sweep(steps: list[float], frames: int = 4, n: int = 4,
                  moving: str = "light") -> Sweep:
    """The half-covered 1 x 1 light over probes across the penumbra, with the light
    (``moving="light"``) or the occluding plate (``"occluder"``) moved by ``step`` along
    x per frame (``frames`` frames): the change of each probe's irradiance from frame to
    frame against the exact change."""
    if moving not in ("light", "occluder"):
        raise ValueError(f"moving must be 'light' or 'occluder', got {moving!r}")
    cases = []
    for s in steps:
        scenes = []
        for f in range(frames):
            scn, _ = _half_plane_scene(1.0, 0.2, n)
            probe, occ = scn.objects
            moved = transformed(Scene((occ,), scn.lights), 1.0, (f * s, 0, 0))
            light = (moved if moving == "light" else scn).lights[0]
            occ = moved.objects[0] if moving == "occluder" else occ
            scenes.append(Scene((probe, occ), (light,)))

        def fn(scn: Scene, p: np.ndarray, nn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            b = scn.lights[0].bounds
            x1 = scn.objects[1].bounds[1, 0]  # the plate's edge
            return parallel_truth(p, nn, (b[0, 0], b[1, 0], b[0, 1], b[1, 1], 2.0),
                                  [(x1 - 2.0, x1, -1.0, 1.0, 1.0)]), np.zeros(len(p))
        cases.append(_case(s, scenes, fn))
    what = "light" if moving == "light" else "occluding plate"
    return Sweep("flicker" if moving == "light" else "flicker_occluder",
                 f"{what} moving by tiny steps from frame to frame",
                 f"{what} step per frame (light size 1)", "log",
                 "exact frame-to-frame change", cases,
                 [(1 / 32, "hq R=32 pixel"), (1 / 8, "hq R=8 pixel")],
                 note="The shadow edge here is aligned with the pixel columns (the worst "
                 "case): counts change by whole columns.  For steps below a pixel most "
                 "frames change nothing (rms ratio << 1) and some jump by 1 / R (ratio >> "
                 "1: popping); only steps of several pixels give the true change (ratio ~ "
                 "1)." + (" lq R=256 weighted does not change at all for steps below 1e-3."
                          if moving == "light" else " The plate sits halfway between the "
                          "light and the probes, so a step of the plate moves its shadow "
                          "edge on the light's image by twice the step."))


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
            flicker_sweep([0.003], 3, n, moving="occluder"),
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
        flicker_sweep([1e-4, 1e-3, 3e-3, 0.01, 0.03, 0.1], 8, n, moving="occluder"),
    ]
