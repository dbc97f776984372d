"""The frame loop: every frame of an animation equals a fresh sample() of that frame, array
for array, while holds and local moves keep what nothing changed; save / resume."""

from __future__ import annotations

import numpy as np
import pytest

from softocc.animate import Animator, sample_frames
from softocc.sampling import sample
from softocc.scene.animation import load_animated, scene_at
from tests.helpers import camera_toml, lamp_toml, object_toml

ARRAYS = ("positions", "normals", "sampled", "counts", "unoccluded", "visibility",
          "irradiance", "unshadowed", "pair_resolution", "known", "weighted",
          "weighted_unoccluded")

FLOOR_BOXES = (object_toml("floor", "plane", size=[8, 8], subdivisions=12)
               + object_toml("a", "box", extents=[1, 1, 1], translate=[-2, -2, 0.5])
               + object_toml("b", "box", extents=[1, 1, 1], translate=[2, 2, 0.5])
               + lamp_toml())

# Global mode: a box slides and holds, then the light dims and turns red, then moves.
SLIDE = FLOOR_BOXES + """
[[animation]]
target = "b"
[[animation.key]]
frame = 0
[[animation.key]]
frame = 2
translate = [0.6, 0, 0]

[[animation]]
target = "lamp"
[[animation.key]]
frame = 3
[[animation.key]]
frame = 4
intensity = 5.0
color = [1, 0.2, 0.2]
translate = [0, 0, 0]
[[animation.key]]
frame = 5
translate = [0.3, 0, 0]
"""

# Perspective mode, weighted estimator: a box turns, then the camera orbits.
ORBIT = camera_toml([0, -9, 5], [0, 0, 0], size=[32, 24]) + FLOOR_BOXES + """
[[animation]]
target = "a"
interpolation = "smooth"
[[animation.key]]
frame = 0
[[animation.key]]
frame = 2
rotate = [0, 0, 30]

[[animation]]
target = "camera"
[[animation.key]]
frame = 2
[[animation.key]]
frame = 3
rotate = [0, 0, 20]
"""


@pytest.mark.parametrize("text, options, hows", [
    (SLIDE, {"resolution": 8},
     ["full (first frame)", "incremental", "incremental", "unchanged", "incremental",
      "full (a light moved)"]),
    (ORBIT, {"resolution": 8, "estimator": "weighted"},
     ["full (first frame)", "incremental", "incremental", "full (the camera moved)"]),
])
def test_every_frame_equals_a_fresh_sample(tmp_path, text, options, hows):
    p = tmp_path / "anim.toml"
    p.write_text(text)
    animated = load_animated(p)
    got = list(sample_frames(animated, **options))
    assert [f.how for f in got] == hows
    for f in got:
        fresh = sample(scene_at(animated, f.frame), **options)
        for name in ARRAYS:
            a, b = getattr(f.result, name), getattr(fresh, name)
            assert (a is None) == (b is None), name
            assert a is None or np.array_equal(a, b), (f.frame, name)
        jobs = fresh.stats["5-7 per vertex"]["jobs"]
        assert f.reused + f.recomputed == jobs, f.frame
        if f.how == "incremental":
            assert f.reused > 0 and f.recomputed < jobs
    # The intensity / colour change re-ran no query.
    if text is SLIDE:
        assert got[4].recomputed == 0 and got[4].reused > 0


def test_other_methods_sample_in_full(tmp_path):
    p = tmp_path / "anim.toml"
    p.write_text(SLIDE)
    got = list(sample_frames(load_animated(p), [0, 1], method="lq5", resolution=8))
    assert got[1].how.startswith("full (reuse needs method hq")


def test_save_and_resume(tmp_path):
    p = tmp_path / "anim.toml"
    p.write_text(SLIDE)
    animated = load_animated(p)
    a = Animator(animated, resolution=8)
    a.step(0)
    state = a.save(tmp_path / "state.pkl")
    b = Animator.resume(state, animated, resolution=8)
    f = b.step(1)
    assert f.how == "incremental"
    assert np.array_equal(f.result.counts, sample(scene_at(animated, 1), resolution=8).counts)
    with pytest.raises(ValueError, match="saved with options"):
        Animator.resume(state, animated, resolution=16)
