"""Item buffers: per-pixel ids in the color buffer, reduced to sparse weighted histograms.

An *item* is whatever a caller numbers: a triangle, a patch, an object.  Drawn with
``colors=item_colors(ids)`` (the same id on each vertex of an item's triangles), the RGBA8
color buffer holds at each pixel the id of the item seen there, R << 16 | G << 8 | B
(24 bits; 0 is no item, the usual clear color).  ``ctx.items(weights=W)`` reduces the color
buffer to an ``ItemHistogram``: each id seen, with the sum of ``W`` over its pixels.  In a
batch, ``b.items(weights=W)`` does it for every job in the compiled pass (see
raster.execute.reduce_items); the moderngl adapter reads its color attachment back and
reduces it here, in numpy, in the same order, so both give the same bits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MAX_ITEM = (1 << 24) - 1


@dataclass(frozen=True)
class ItemHistogram:
    """Sparse per-job histograms in CSR form: job j's items are ``ids[offsets[j]:
    offsets[j + 1]]`` (int64, ascending, each > 0), with ``weights`` (float64) the sum of
    the weight image over the pixels that showed each (pixels in row-major order, rows
    bottom-up; 1 per pixel without weights)."""

    offsets: np.ndarray
    ids: np.ndarray
    weights: np.ndarray

    @property
    def jobs(self) -> int:
        """The number of jobs (1 for a plain context's histogram)."""
        return len(self.offsets) - 1

    def job(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        """(ids, weights) of job ``j``."""
        a, b = self.offsets[j], self.offsets[j + 1]
        return self.ids[a:b], self.weights[a:b]


def item_colors(ids: object) -> np.ndarray:
    """(N, 3) float32 colors that store the integer ``ids`` (N,) in [0, 2**24) exactly in
    an RGBA8 color buffer (R << 16 | G << 8 | B, as ``n / 255`` per channel)."""
    a = np.asarray(ids)
    if a.ndim != 1 or not np.issubdtype(a.dtype, np.integer):
        raise ValueError(f"item ids must be a 1-D integer array, got {a.dtype} {a.shape}")
    if a.size and (a.min() < 0 or a.max() > MAX_ITEM):
        raise ValueError(f"item ids must lie in [0, {MAX_ITEM}]")
    a = a.astype(np.int64)
    rgb = np.stack([(a >> 16) & 255, (a >> 8) & 255, a & 255], axis=1)
    return (rgb / 255.0).astype(np.float32)


def decode(color: np.ndarray) -> np.ndarray:
    """The item ids (..., H, W) int64 of RGBA8 color buffers (..., H, W, 4)."""
    c = color.astype(np.int64)
    return (c[..., 0] << 16) | (c[..., 1] << 8) | c[..., 2]


def histogram(color: np.ndarray, weights: np.ndarray | None) -> ItemHistogram:
    """The item histograms of color buffers (J, H, W, 4) uint8, weighted by ``weights``
    (H, W) or (J, H, W) float32, or 1 per pixel when None: what the compiled pass computes,
    summed in the same order (each id's pixels in row-major order, from 0.0)."""
    J, h, w = color.shape[:3]
    ids = decode(color).reshape(J, h * w)
    if weights is None:
        wt = np.ones(ids.shape)
    else:
        wt = np.broadcast_to(np.asarray(weights, np.float32), (J, h, w)).reshape(J, h * w)
    keep = ids > 0
    job = np.broadcast_to(np.arange(J)[:, None], ids.shape)[keep]
    key, inv = np.unique(job * (MAX_ITEM + 1) + ids[keep], return_inverse=True)
    sums = np.zeros(len(key))
    np.add.at(sums, inv.reshape(-1), wt[keep].astype(np.float64))
    offsets = np.searchsorted(key >> 24, np.arange(J + 1))
    return ItemHistogram(offsets.astype(np.int64), key & MAX_ITEM, sums)


def from_lists(ids: np.ndarray, sums: np.ndarray, n: np.ndarray) -> ItemHistogram:
    """The ``ItemHistogram`` of the compiled pass's per-job lists: ``ids`` (J, cap),
    ``sums`` (J, cap), the first ``n[j]`` entries of row j in the order first seen."""
    J, cap = ids.shape
    offsets = np.concatenate([[0], np.cumsum(n)]).astype(np.int64)
    job = np.repeat(np.arange(J), n)
    flat = job * cap + np.arange(offsets[-1]) - offsets[:-1][job]
    i = ids.reshape(-1)[flat].astype(np.int64)
    # Ids are distinct within a job: sorting (job, id) keys orders each job's ids.
    order = np.argsort((job << 24) | i)
    return ItemHistogram(offsets, i[order], sums.reshape(-1)[flat][order])
