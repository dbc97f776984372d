"""Compiled per-job geometry of stages 5-7, built chunk by chunk inside ``run_pass``.

The receiver planes of a chunk of jobs (``receiver_planes``) in one nopython kernel: per
job, whether every light it counts lies wholly above the receiver's tangent plane, and
then that plane.  The same arithmetic, in the same order, as the numpy formulation it
replaces (``np.einsum`` sums a 3-vector's products as (x + z) + y; d = -(n . p) - margin),
so the planes, and the clusters they cull, are the same bits.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, error_model="numpy")
def _receiver_planes(normals: np.ndarray, points: np.ndarray, margin: np.ndarray,
                     masks: np.ndarray, mask_light: np.ndarray, corners: np.ndarray,
                     out: np.ndarray) -> None:
    # Serial: a chunk's planes are a few hundred nanoseconds a job, below what a parallel
    # region costs to start on a shared machine.
    n_jobs = normals.shape[0]
    for j in range(n_jobs):
        nx, ny, nz = normals[j, 0], normals[j, 1], normals[j, 2]
        d = -((nx * points[j, 0] + nz * points[j, 2]) + ny * points[j, 1]) - margin[j]
        above = True
        for m in range(masks.shape[0]):
            if not masks[m, j]:
                continue
            c = corners[mask_light[m]]
            lowest = np.inf
            for k in range(c.shape[0]):
                lowest = min(lowest, (nx * c[k, 0] + nz * c[k, 2]) + ny * c[k, 1])
            if not lowest + d > 0:
                above = False
                break
        if above:
            out[j, 0], out[j, 1], out[j, 2], out[j, 3] = nx, ny, nz, d
        else:
            out[j, 0], out[j, 1], out[j, 2], out[j, 3] = 0.0, 0.0, 0.0, 1.0


def receiver_planes(normals: np.ndarray, points: np.ndarray, margin: np.ndarray,
                    groups: list, light_corners: np.ndarray) -> np.ndarray:
    """Per job (n, 4) the receiver's tangent plane (a, b, c, d: a x + b y + c z + d >= 0
    kept), raised by ``margin`` (n,) world units along the unit ``normals`` (n, 3) from
    ``points`` (n, 3), where every light the job counts (``groups``: the jobs' query
    groups, lists of (light, side, (n,) bool)) lies wholly above it (its box corners
    ``light_corners`` (L, 8, 3)); else (0, 0, 0, 1), which keeps everything."""
    entries = [(light, on) for group in groups for light, _, on in group]
    n = len(normals)
    masks = (np.stack([on for _, on in entries]) if entries
             else np.zeros((0, n), dtype=np.bool_))
    out = np.empty((n, 4))
    _receiver_planes(np.ascontiguousarray(normals, np.float64),
                     np.ascontiguousarray(points, np.float64),
                     np.ascontiguousarray(margin, np.float64), masks,
                     np.array([light for light, _ in entries], dtype=np.int64),
                     np.ascontiguousarray(light_corners, np.float64), out)
    return out
