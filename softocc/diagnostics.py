"""Warnings for results that would otherwise be silently wrong.

``sample`` and ``shade.render`` call these: a light too small for the query resolution, a
light that reaches no vertex, a result that is all zero, a camera inside a closed object.
Each warning (``UserWarning``) names the cause and, where one exists, the remedy.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING

import numpy as np

from .geometry import is_closed

if TYPE_CHECKING:  # annotations only: no import at run time
    from .scene import Scene

# A light covering fewer pixels of a query than this is counted too coarsely to trust.
MIN_PIXELS = 4
# Warn when the vertex-light pairs counted so coarsely (or not at all) carry more than this
# share of the unshadowed irradiance: a few grazing pairs are normal, a real share is not.
LOST_SHARE = 0.01
# The largest R that resolution="auto" gives an lq job to resolve its lights.
LQ_AUTO_MAX = 1024


def _warn(message: str) -> None:
    # The warning points at the first caller outside softocc (the caller of sample() /
    # render()), however deep in the stages the check ran.
    warnings.warn(message, UserWarning, stacklevel=_outside_level())


def _outside_level() -> int:
    """The ``stacklevel`` of ``warnings.warn`` called in ``_warn`` that names the first
    frame outside the softocc package."""
    import sys
    from pathlib import Path
    from types import FrameType

    package = str(Path(__file__).resolve().parent)
    frame: FrameType | None = sys._getframe(2)
    level = 2  # _warn's caller is level 2
    while frame is not None and frame.f_code.co_filename.startswith(package):
        frame, level = frame.f_back, level + 1
    return level


def lq_footprint(mvps: np.ndarray, points: np.ndarray, normals: np.ndarray,
                 centers: np.ndarray, solid_angle: np.ndarray,
                 half_tan: float) -> tuple[np.ndarray, np.ndarray]:
    """How many pixels each light covers in lq's view along the normal, per job.

    ``mvps`` (J, 4, 4): the jobs' frusta; ``points`` / ``normals`` (J, 3): their vertices;
    ``centers`` (L, 3): the lights' centres; ``solid_angle`` (J, L): each light's projected
    (cosine-weighted) solid angle at the vertex, steradians (unshadowed irradiance /
    radiance); ``half_tan``: tan of half the view's field of view.  Returns (pixels (J, L):
    the expected footprint at R = 1, so R x R pixels give pixels * R**2; in_view (J, L)
    bool: the light's centre projects inside the view).  A pixel at angle t from the axis
    subtends (2 half_tan / R)**2 cos(t)**3 sr and a small light's solid angle is its
    projected one / cos(t), hence pixels = solid_angle / ((2 half_tan)**2 cos(t)**4)."""
    c = np.concatenate([centers, np.ones((len(centers), 1))], axis=1)
    clip = np.einsum("jab,lb->jla", mvps, c)
    x, y, w = clip[..., 0], clip[..., 1], clip[..., 3]
    in_view = (w > 0) & (np.abs(x) <= w) & (np.abs(y) <= w)
    d = centers[None] - points[:, None]
    cos = np.einsum("jld,jd->jl", d, normals) / np.maximum(np.linalg.norm(d, axis=2), 1e-300)
    cos = np.clip(cos, 1e-6, 1.0)
    return solid_angle / ((2.0 * half_tan) ** 2 * cos ** 4), in_view


def lq_resolution(pixels: np.ndarray, lit: np.ndarray) -> np.ndarray:
    """Per job (J,) the power-of-two R (4 ... LQ_AUTO_MAX) at which every lit light of
    the job covers MIN_PIXELS, from ``lq_footprint``'s ``pixels`` (J, L) and ``lit``
    (J, L) bool; what resolution="auto" gives an lq job at least."""
    need = np.sqrt(MIN_PIXELS / np.maximum(np.where(lit, pixels, np.inf), 1e-300)).max(
        axis=1, initial=0.0)
    return np.clip(2 ** np.ceil(np.log2(np.maximum(need, 1.0))), 4, LQ_AUTO_MAX).astype(int)


def check_lq(pixels: np.ndarray, in_view: np.ndarray, lit: np.ndarray, energy: np.ndarray,
             res: np.ndarray, known: np.ndarray, resolution: int | str, c_deg: float) -> None:
    """Warn when lq's lights are too small in its wide view, per job: ``pixels`` /
    ``in_view`` from ``lq_footprint``, ``lit`` (J, L) bool, ``energy`` (J, L) unshadowed
    irradiance, ``res`` (J,) the R each job ran at, ``known`` (J,) bool decided without
    drawing (those are exact), ``resolution`` as given to sample().  Says the R that
    would resolve them."""
    drawn = lit & ~known[:, None]
    total = energy[lit].sum()
    outside = drawn & ~in_view
    small = drawn & in_view & (pixels * res[:, None] ** 2 < MIN_PIXELS)
    share = energy[outside | small].sum() / total if total > 0 else 0.0
    if share <= LOST_SHARE:
        return
    at = f"R = {resolution}" if resolution != "auto" else f"the R picked (at most {LQ_AUTO_MAX})"
    parts = []
    if small.any():
        # The least R at which the pairs still under MIN_PIXELS carry at most LOST_SHARE.
        need = np.sqrt(MIN_PIXELS / np.maximum(pixels[small], 1e-300))
        order = np.argsort(need)
        e = energy[small][order]
        above = e[::-1].cumsum()[::-1] - e  # energy of the pairs needing more than each
        r_need = int(np.ceil(need[order][np.argmax(above <= LOST_SHARE * total)]))
        hint = (f"R = {r_need} resolves them" if r_need <= 4096
                else "no resolution up to 4096 resolves them")
        parts.append(f"{int(small.sum())} cover under {MIN_PIXELS} pixels at {at} ({hint})")
    if outside.any():
        parts.append(f"{int(outside.sum())} have the light's centre outside lq's "
                     f"{180 - c_deg:g}-degree view (no resolution helps)")
    _warn(f"method 'lq': of {int(lit.sum())} lit vertex-light pairs, " + " and ".join(parts)
          + f"; they carry {share:.0%} of the unshadowed irradiance, counted coarsely or as "
          "0. method='hq' fits each query to its light")


def check_reach(names: list[str], reached: np.ndarray, in_front: np.ndarray,
                sampled: int) -> None:
    """Warn for each light that lights nothing: ``reached`` (L,) bool, it lights some
    sampled vertex; ``in_front`` (L,) bool, some object vertex lies in front of its
    emitting plane(s); ``sampled``: how many vertices were sampled (with none, only the
    lights facing away from every object are worth a word)."""
    for name, r, front in zip(names, reached, in_front, strict=True):
        if not front:
            _warn(f"light {name!r} faces away from everything: every object vertex lies "
                  "behind its emitting plane, so it lights nothing (check its normal, or "
                  "make it two-sided)")
        elif not r and sampled:
            _warn(f"light {name!r} lights no sampled vertex: those in front of it face "
                  "away from it or lie outside its angle of influence")


def check_coverage(names: list[str], lit: np.ndarray, energy: np.ndarray,
                   unoccluded: np.ndarray, known: np.ndarray, res: np.ndarray) -> None:
    """Warn for each light whose queries saw no pixel of it where it should light the
    vertex: per (vertex, light) (V, L) ``lit`` bool, unshadowed ``energy``, ``unoccluded``
    counts, ``known`` (decided without drawing), ``res`` the R used."""
    for i, name in enumerate(names):
        total = energy[lit[:, i], i].sum()
        blind = lit[:, i] & ~known[:, i] & (unoccluded[:, i] == 0)
        if total <= 0 or energy[blind, i].sum() <= LOST_SHARE * total:
            continue
        rs = np.unique(res[blind, i])
        at = f"R = {int(rs[0])}" if len(rs) == 1 else f"R = {int(rs.min())} ... {int(rs.max())}"
        _warn(f"light {name!r}: {int(blind.sum())} of {int(lit[:, i].sum())} lit vertex-light "
              f"pairs ({energy[blind, i].sum() / total:.0%} of its unshadowed irradiance) "
              f"counted no light pixel at {at}: the light is too small or thin, or seen too "
              "edge-on, to cover one pixel centre of their queries, and their irradiance "
              "reads 0; a higher resolution covers it")


def check_all_zero(irradiance: np.ndarray, culled_by: np.ndarray, sampled: int,
                   lit_pairs: int) -> None:
    """Warn when every irradiance is 0, naming the first cause that applies: the stage
    that culled the objects (``culled_by`` (K,), as SampleResult's), no vertex sampled, no
    lit vertex-light pair, or nothing counted."""
    if irradiance.any():
        return
    if sampled == 0:
        stage = {1: "stage 1: the camera sees no object", 2: "stage 2: the camera sees no "
                 "object unhidden", 3: "stage 3: no object lies in a light's frustum"}
        cause = ("no vertex was sampled ("
                 + "; ".join(stage[k] for k in sorted(set(culled_by.tolist()) - {0}))
                 + ")" if culled_by.any() else "no vertex was sampled")
    elif lit_pairs == 0:
        cause = "no light reaches a sampled vertex"
    else:
        cause = (f"none of the {lit_pairs} lit vertex-light pairs counted a visible light "
                 "pixel (everything is in shadow, or the lights cover no pixel)")
    _warn(f"the result is all zero: {cause}")


def winding_number(point: np.ndarray, positions: np.ndarray, triangles: np.ndarray) -> float:
    """The winding number of a triangle mesh around ``point``: the sum of its triangles'
    signed solid angles / 4 pi (van Oosterom and Strackee).  1 inside a closed mesh wound
    counter-clockwise seen from outside, 0 outside, -1 inside an inward-wound one (a room
    seen from within)."""
    a, b, c = (np.asarray(positions, np.float64)[triangles[:, k]] - point for k in range(3))
    la, lb, lc = (np.linalg.norm(v, axis=1) for v in (a, b, c))
    det = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = (la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", a, c) * lb
           + np.einsum("ij,ij->i", b, c) * la)
    return float(2.0 * np.arctan2(det, den).sum() / (4.0 * np.pi))


def check_camera(scene: Scene) -> None:
    """Warn when the camera's eye lies inside a closed object (winding number about 1):
    the view then sees that object's inside and little else."""
    if scene.camera is None:
        return
    eye = np.asarray(scene.camera.eye, dtype=np.float64)
    for o in scene.objects:
        lo, hi = o.bounds
        if ((eye > lo) & (eye < hi)).all() and is_closed(o.positions, o.triangles) \
                and winding_number(eye, o.positions, o.triangles) > 0.5:
            _warn(f"the camera's eye {eye.tolist()} lies inside the closed object "
                  f"{o.name!r}: the view sees its inside faces (move the camera, or sample "
                  "in global mode)")
