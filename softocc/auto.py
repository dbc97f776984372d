"""The error model and level choice of ``resolution="auto"``: pilot classes, per-class
error tables per level, and the Lagrangian that spends pixels where they cut the error."""

from __future__ import annotations

import numpy as np

# resolution="auto": every job that an occluder can reach is drawn first at AUTO_PILOT (the
# pilot); its counts sort it into a class and estimate the shadowed irradiance the
# tolerance is relative to; auto_resolution then draws again the jobs whose modelled error
# a larger R reduces most per pixel.  AUTO_MODEL[estimator][class][i] is the mean
# irradiance error at AUTO_LEVELS[i] per unit of unshadowed irradiance of the jobs of that
# class ("penumbra": the pilot saw a partial shadow or fewer than AUTO_MIN_PIXELS light
# pixels; "clean": all or nothing of the light visible), the largest over the shipped
# scenes, measured against converged runs by ``tools/bench.py --auto`` (docs/auto.md;
# those tables were measured before the clip-space horizon: the ratio and weighted
# penumbra rows here take the larger of them and scenes/room.toml re-measured since).
AUTO_LEVELS = (16, 32, 64, 128, 256)
AUTO_PILOT = AUTO_LEVELS[0]
AUTO_MIN_PIXELS = 8
AUTO_REDRAW = 1024  # a drawn job's cost beyond its pixels (setup, culls), in pixels
AUTO_MODEL = {
    "ratio": {"penumbra": (2.9e-2, 2.3e-2, 2.3e-2, 2.1e-2, 2.1e-2),
              "clean": (8.3e-4, 4.6e-4, 1.6e-4, 7.8e-5, 7.8e-5)},
    "weighted": {"penumbra": (3.4e-2, 1.2e-2, 5.3e-3, 1.4e-3, 5.6e-4),
                 "clean": (0.0, 0.0, 0.0, 0.0, 0.0)},
    "weighted_ratio": {"penumbra": (2.5e-2, 1.3e-2, 7e-3, 8.9e-4, 3.6e-4),
                       "clean": (8.3e-4, 4.5e-4, 1.4e-4, 4.6e-5, 3.1e-5)},
}


def auto_penumbra(e: np.ndarray, a: np.ndarray, b: np.ndarray, unoccluded: np.ndarray,
                  estimator: str) -> np.ndarray:
    """Elementwise, whether a pilot query pair is of the "penumbra" class of AUTO_MODEL:
    it covers unshadowed irradiance ``e`` > 0 and saw part of its light hidden (0 < ``a``
    < ``b``: the occluded and unoccluded weighted sums, or counts for "ratio") or fewer
    than AUTO_MIN_PIXELS light pixels (``unoccluded`` counts: too few to tell).  With
    "weighted" every pair is: each carries the light's own pixel quantisation."""
    if estimator == "weighted":
        return np.ones(np.shape(e), dtype=bool)
    return (e > 0) & (((a > 0) & (a < b)) | (unoccluded < AUTO_MIN_PIXELS))


def auto_pass_levels(pilots: list, tolerance: float, estimator: str) -> tuple[list, dict]:
    """The final R of every job of one pass from its pilots: ``pilots`` are the pass's
    pieces in row order (one, or one per chunk of a split run), each ``(res, found,
    e_job, penumbra, shadowed)`` as ``_Runner.scatter`` draws them (``res`` 0: known
    without drawing).  ``auto_resolution`` over the drawn jobs of every piece, for the
    error budget ``tolerance`` x the pass's estimated shadowed irradiance; no job falls
    below its pilot's R (lq's least R).  Returns (per piece its final res, the "auto"
    statistics of the pass)."""
    res0 = np.concatenate([pc[0] for pc in pilots])
    e_job = np.concatenate([pc[2] for pc in pilots])
    penumbra = np.concatenate([pc[3] for pc in pilots])
    shadowed = np.concatenate([pc[4] for pc in pilots])
    drawn = np.flatnonzero(res0 > 0)
    budget = tolerance * float(shadowed.sum())
    R, modelled = auto_resolution(e_job[drawn], penumbra[drawn], budget, estimator)
    res = res0.copy()
    res[drawn] = np.maximum(R, res0[drawn])
    stats = {"pilot jobs": len(drawn), "penumbra jobs": int(penumbra[drawn].sum()),
             "redrawn": int((res != res0).sum()), "modelled error": modelled,
             "budget": budget}
    return np.split(res, np.cumsum([len(pc[0]) for pc in pilots])[:-1]), stats


def auto_resolution(e_job: np.ndarray, penumbra: np.ndarray, budget: float,
                    estimator: str) -> tuple[np.ndarray, float]:
    """Per drawn job the side R of its viewport (one of AUTO_LEVELS; AUTO_PILOT keeps the
    pilot's counts) and the modelled mean error sum_j e_j kappa_j(R_j), given the
    unshadowed irradiance ``e_job`` (J,) each job covers, its class ``penumbra`` (J,) bool
    and the error ``budget`` (the tolerance times the estimated shadowed irradiance, same
    units as ``e_job``).  The pixels drawn again, AUTO_REDRAW + R^2 per redrawn job, are
    minimised subject to the modelled error <= ``budget``: each job takes the level that
    minimises its cost + lambda e_j kappa_j(R), lambda bisected (log scale) to the
    smallest that meets the budget.  When no choice meets it, the budget becomes the
    least modelled error plus 1 % (the returned error then exceeds ``budget``)."""
    model = AUTO_MODEL[estimator]
    levels = np.asarray(AUTO_LEVELS, dtype=np.float64)
    e = np.maximum(np.asarray(e_job, dtype=np.float64), 0.0)
    kappa = np.where(np.asarray(penumbra, dtype=bool)[:, None],
                     np.asarray(model["penumbra"])[None], np.asarray(model["clean"])[None])
    err = e[:, None] * kappa
    cost = np.where(levels == AUTO_PILOT, 0.0, AUTO_REDRAW + levels ** 2)[None]
    rows = np.arange(len(e))

    def pick(log_lam: float) -> tuple[np.ndarray, float]:
        i = np.argmin(cost + np.exp(log_lam) * err, axis=1)
        return i, float(err[rows, i].sum())

    lo, hi = -20.0, 80.0
    least = float(err.min(axis=1).sum())
    if least > budget:
        # Out of reach: the cheapest choice within 1 % of the least modelled error.
        budget = least * 1.01
    if pick(lo)[1] <= budget:
        hi = lo
    else:
        for _ in range(24):
            mid = 0.5 * (lo + hi)
            if pick(mid)[1] <= budget:
                hi = mid
            else:
                lo = mid
    i, total = pick(hi)
    return levels[i].astype(np.int64), total
