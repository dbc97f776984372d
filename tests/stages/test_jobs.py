"""The compiled per-job geometry of stages 5-7: the hierarchical cluster cull and the
receiver planes give exactly what the flat (numpy) formulations give."""

from __future__ import annotations

import numpy as np
import pytest

from softocc.geometry import box_tree, boxes_in_frusta, fit_frusta
from softocc.stages import vertex as vx
from softocc.stages.jobs import receiver_planes


def _frusta(rng: np.random.Generator, J: int) -> np.ndarray:
    eyes = np.c_[rng.uniform(-10, 10, (J, 2)), rng.uniform(-0.5, 1.0, J)]
    light = np.array([[x, y, z] for x in (-1.0, 1.0) for y in (-1.0, 1.0)
                      for z in (5.9, 6.0)])
    targets = np.tile([0.0, 0.0, 6.0], (J, 1)) + rng.normal(0, 1.0, (J, 3))
    return fit_frusta(eyes, targets, light[None] + targets[:, None] - [0, 0, 6.0],
                      np.full(J, 1e-3), 10.0)[0]


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("K", [1, 5, 37, 600])
def test_the_box_tree_cull_equals_the_flat_one(seed: int, K: int) -> None:
    rng = np.random.default_rng(seed)
    lo = rng.uniform(-10, 10, (K, 3)) * [1, 1, 0.3]
    # Boxes of every size, some sharing faces with others (ties at the nodes' bounds).
    hi = lo + rng.choice([0.0, 0.01, 0.5, 4.0], size=(K, 3))
    hi[::3] = lo[::3] + 0.5
    bounds = np.stack([lo, hi], axis=1)
    J = 700
    mvps = _frusta(rng, J)
    planes = np.zeros((J, 4))
    planes[:, 3] = 1.0
    tilted = rng.random(J) < 0.6
    planes[tilted, :3] = rng.normal(0, 1, (int(tilted.sum()), 3)) + [0, 0, 3]
    planes[tilted, 3] = rng.uniform(-1, 1, int(tilted.sum()))
    flat = boxes_in_frusta(mvps, bounds, planes)
    tree = boxes_in_frusta(mvps, bounds, planes, box_tree(bounds))
    assert 0 < flat.sum() < flat.size or K == 1
    np.testing.assert_array_equal(tree, flat)
    by_box = boxes_in_frusta(mvps, bounds, planes, box_tree(bounds), by_box=True)
    np.testing.assert_array_equal(by_box, flat.T)
    assert by_box.flags.c_contiguous


def test_box_tree_nodes_hold_their_boxes() -> None:
    rng = np.random.default_rng(5)
    lo = rng.uniform(-5, 5, (50, 3))
    bounds = np.stack([lo, lo + rng.uniform(0, 1, (50, 3))], axis=1)
    centre, half, child, start, end, order = box_tree(bounds, leaf=3)
    assert sorted(order.tolist()) == list(range(50))
    for node in range(len(centre)):
        mine = bounds[order[start[node]:end[node]]]
        # The union of its boxes, to the rounding of centre +- half (the cull's margin).
        np.testing.assert_allclose(centre[node] - half[node], mine[:, 0].min(0), atol=1e-14)
        np.testing.assert_allclose(centre[node] + half[node], mine[:, 1].max(0), atol=1e-14)
        if child[node] < 0:
            assert end[node] - start[node] <= 3
        else:
            assert (start[child[node]], end[child[node] + 1]) == (start[node], end[node])


def test_receiver_planes_match_their_numpy_formulation() -> None:
    rng = np.random.default_rng(2)
    n = 300
    normals = rng.normal(0, 1, (n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    points = rng.uniform(-3, 3, (n, 3))
    margin = rng.uniform(0, 1e-3, n)
    corners = np.stack([np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (0, 0.1)])
                        + c for c in ([0, 0, 4.0], [3, 0, 1.0])])
    light = rng.integers(0, 2, n)
    groups = [[(lo, 0, light == lo) for lo in range(2)]]
    got = receiver_planes(normals, points, margin, groups, corners)
    d = -np.einsum("jk,jk->j", normals, points) - margin
    above = np.ones(n, dtype=bool)
    for lo, _, on in groups[0]:
        lowest = np.einsum("jk,ck->jc", normals, corners[lo]).min(axis=1) + d
        above &= ~on | (lowest > 0)
    want = np.zeros((n, 4))
    want[:, 3] = 1.0
    want[above, :3], want[above, 3] = normals[above], d[above]
    assert 0 < above.sum() < n
    np.testing.assert_array_equal(got, want)


def test_hq_pass_builds_the_same_frusta_chunk_by_chunk() -> None:
    rng = np.random.default_rng(3)
    V = 50
    pts = rng.uniform(-2, 2, (V, 3)) * [1, 1, 0]
    nrm = np.tile([0.0, 0.0, 1.0], (V, 1))
    rec = vx.Receivers(pts, nrm, pts + nrm * 1e-4, np.full(V, 1e-3))
    corners = np.stack([np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (3, 3.1)])
                        + [c, 0, 0] for c in (-2.0, 2.0)])
    sides = rng.integers(-1, 1, (V, 2))
    p, jv, jl = vx.hq_pass(rec, sides, corners, corners.mean(axis=1), 10.0)
    whole = fit_frusta(rec.eyes[jv], corners.mean(axis=1)[jl], corners[jl], rec.near[jv],
                       10.0)[0]
    np.testing.assert_array_equal(p.mvps, whole)
    np.testing.assert_array_equal(np.concatenate([p.frusta(slice(a, a + 7))
                                                  for a in range(0, len(p), 7)]), whole)
    sub = p.subset(np.arange(len(p))[::3])
    np.testing.assert_array_equal(sub.mvps, whole[::3])
    (group,) = sub.groups
    for lo, s, on in group:
        np.testing.assert_array_equal(on, (jl[::3] == lo) & (sides[jv, jl][::3] == s))
