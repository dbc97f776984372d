"""Running the stability sweeps: method configurations, a sweep run per configuration,
its metrics against the truth (see ``softocc.validation``)."""

from __future__ import annotations

import inspect
import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..sampling import sample
from ..scene.model import Camera, Scene
from .scenes import box, plate, quad_light
from .sweeps import C_DEG, Sweep, sweeps

FAIL = 0.1  # error (in units of the unshadowed irradiance) above which a method fails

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
    from ..geometry import box_corners, fit_frusta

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


def ranges(xs: np.ndarray, mask: np.ndarray) -> str:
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
                    f"E = 0) at {ranges(xs, run.culls > 0)}")
    if run.skips.any():
        bits.append("skips the light (its whole box behind the vertex's plane; E = 0) at "
                    f"{ranges(xs, run.skips > 0)}")
    if run.missed.any():
        bits.append(f"counts no light fragment (E = 0) at {ranges(xs, run.missed > 0)}")
    if run.fallbacks.any():
        bits.append(f"falls back to hq at {ranges(xs, run.fallbacks > 0)}")
    if run.clamped.any():
        bits.append(f"clamps the frustum to 180 - C at {ranges(xs, run.clamped > 0)}")
    nw = sum(len(w) for w in run.warned)
    if nw:
        first = next(m for w in run.warned for m in w)
        bits.append(f"{nw} warning(s), e.g. {first[:80]!r}")
    f = run.fails & (run.missed == 0) & (run.skips == 0) & (run.culls == 0)
    if f.any():
        under = f & (run.bias < 0)
        over = f & (run.bias > 0)
        if under.any():
            bits.append(f"underestimates at {ranges(xs, under)}")
        if over.any():
            bits.append(f"overestimates at {ranges(xs, over)}")
    if not run.fails.any():
        bits.append("never fails" + (" (no warning)" if not nw else ""))
    elif not nw:
        bits.append("no warning")
    return "; ".join(bits)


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
