"""Minimal recomputation (the seed's unfinished caching version): after a change, reusing
the old result gives exactly a full run's arrays while re-running only the affected
queries."""

import numpy as np
import pytest

from softocc.sampling import sample

from .stages import box, plane, quad_light, scene


def boxes_scene(x_second: float):
    floor = plane("floor", (8, 8), subdivisions=16)
    a = box("a", (1, 1, 1), center=(-2.0, -2.0, 0.5))
    b = box("b", (1, 1, 1), center=(x_second, 2.0, 0.5))
    return scene([floor, a, b], [quad_light("light", size=(1, 1), center=(0, 0, 4))])


@pytest.mark.parametrize("move", [0.3, 1.5])
def test_reuse_equals_full_run_and_reruns_fewer_queries(move):
    old_scene = boxes_scene(2.0)
    old = sample(old_scene, resolution=16)
    new_scene = boxes_scene(2.0 + move)
    full = sample(new_scene, resolution=16)
    fast = sample(new_scene, resolution=16, reuse=(old_scene, old))
    for name in ("positions", "normals", "sampled", "counts", "unoccluded", "visibility",
                 "irradiance"):
        assert np.array_equal(getattr(fast, name), getattr(full, name)), name
    st_fast, st_full = fast.stats["5-7 per vertex"], full.stats["5-7 per vertex"]
    assert st_fast["reused"] > 0
    assert st_fast["jobs"] + st_fast["reused"] == st_full["jobs"]
    assert st_fast["jobs"] < st_full["jobs"] / 2  # only the vertices near the moved box


def test_reuse_after_a_light_change_recomputes_everything():
    old_scene = boxes_scene(2.0)
    old = sample(old_scene, resolution=16)
    new_scene = scene(list(old_scene.objects), [quad_light("light", size=(1, 1),
                                                            center=(0.5, 0, 4))])
    fast = sample(new_scene, resolution=16, reuse=(old_scene, old))
    full = sample(new_scene, resolution=16)
    assert fast.stats["5-7 per vertex"]["reused"] == 0
    assert np.array_equal(fast.counts, full.counts)


def test_reuse_is_hq_and_all_occluders_only():
    s = boxes_scene(2.0)
    old = sample(s, resolution=8)
    with pytest.raises(ValueError, match="hq"):
        sample(s, method="lq5", resolution=8, reuse=(s, old))
    with pytest.raises(ValueError, match="occluders"):
        sample(s, resolution=8, occluders="receivers", reuse=(s, old))


def test_reuse_after_the_scene_bounds_change_recomputes_everything():
    # The bounds' centre places every float32 mesh and their size offsets the eyes.
    old_scene = boxes_scene(2.0)
    old = sample(old_scene, resolution=8)
    new_scene = boxes_scene(5.0)  # past the floor's edge
    fast = sample(new_scene, resolution=8, reuse=(old_scene, old))
    assert fast.stats["5-7 per vertex"]["reused"] == 0
    assert np.array_equal(fast.counts, sample(new_scene, resolution=8).counts)


def test_reuse_after_an_intensity_change_runs_no_query():
    old_scene = boxes_scene(2.0)
    old = sample(old_scene, resolution=8)
    new_scene = scene(list(old_scene.objects), [quad_light(
        "light", size=(1, 1), center=(0, 0, 4), intensity=3.0, color=(1.0, 0.5, 0.2))])
    fast = sample(new_scene, resolution=8, reuse=(old_scene, old))
    full = sample(new_scene, resolution=8)
    assert fast.stats["5-7 per vertex"]["jobs"] == 0
    assert np.array_equal(fast.irradiance, full.irradiance)
