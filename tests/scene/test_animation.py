"""Animated scene files: [[animation]] tables, interpolation, scene_at / frames, and the
errors that name the file, the key and its line."""

from __future__ import annotations

import numpy as np
import pytest

from softocc.scene import SceneError, load_toml
from softocc.scene.animation import frames, load_animated, scene_at
from tests.helpers import camera_toml, lamp_toml, object_toml

BASE = (camera_toml([0, -6, 3], [0, 0, 0]) + object_toml("floor", "plane", size=[4, 4])
        + object_toml("box", "box", extents=[1, 1, 1], translate=[0, 0, 0.5]) + lamp_toml())

SLIDE = """
[[animation]]
target = "box"
frames = [0, 10]
[[animation.key]]
frame = 0
translate = [-1, 0, 0]
[[animation.key]]
frame = 10
translate = [1, 0, 0]
rotate = [0, 0, 90]

[[animation]]
target = "lamp"
interpolation = "smooth"
[[animation.key]]
frame = 0
intensity = 10.0
[[animation.key]]
frame = 4
intensity = 20.0
color = [1, 0.5, 0.5]
"""


def write(tmp_path, text):
    p = tmp_path / "anim.toml"
    p.write_text(BASE + text)
    return p


def test_keys_interpolate_and_unmoved_targets_are_the_files(tmp_path):
    a = load_animated(write(tmp_path, SLIDE))
    assert a.frame_range == (0, 10)
    s5 = scene_at(a, 5)
    box0 = a.base.objects[1]
    box5 = s5.objects[1]
    # Half-way: translated by 0 and turned 45 degrees about the box's own centre.
    assert np.allclose(box5.bounds.mean(axis=0), box0.bounds.mean(axis=0))
    assert np.allclose(box5.bounds[1, :2], [np.sqrt(0.5)] * 2)
    assert s5.objects[0] is a.base.objects[0]  # the floor is not animated
    # Smooth: eased, so 1/4 of the way in time is 5/32 of the way in intensity.
    assert s5.lights[0].intensity == 20.0
    assert np.isclose(scene_at(a, 1).lights[0].intensity, 10.0 + 10.0 * 5 / 32)
    # The colour holds the file's value before its only key, then that key's.
    assert np.array_equal(scene_at(a, 0).lights[0].color, [0.5 + 0.5, 1, 1])
    assert np.allclose(scene_at(a, 9).lights[0].color, [1, 0.5, 0.5])
    # After the last key the target holds still, bit for bit.
    assert np.array_equal(scene_at(a, 10).objects[1].positions,
                          scene_at(a, 12).objects[1].positions)
    assert len(list(frames(a))) == 11
    assert [s.lights[0].intensity for s in frames(a, [4, 8])] == [20.0, 20.0]


def test_the_static_loader_gives_the_rest_pose(tmp_path):
    p = write(tmp_path, SLIDE)
    assert np.array_equal(load_toml(p).objects[1].positions,
                          load_animated(p).base.objects[1].positions)


def test_camera_orbits_its_target(tmp_path):
    a = load_animated(write(tmp_path, """
[[animation]]
target = "camera"
[[animation.key]]
frame = 0
[[animation.key]]
frame = 8
rotate = [0, 0, 90]
"""))
    cam = scene_at(a, 8).camera
    assert np.allclose(cam.eye, [6, 0, 3]) and np.allclose(cam.target, [0, 0, 0])
    assert scene_at(a, 0).camera is a.base.camera


@pytest.mark.parametrize("text, where, what", [
    ('[[animation]]\ntarget = "boxx"\n[[animation.key]]\nframe = 0\n',
     "animation[0].target", "no object or light"),
    ('[[animation]]\ntarget = "box"\n[[animation.key]]\nframe = 0\nrotat = [0, 0, 1]\n',
     "animation[0].key[0].rotat", "unknown key"),
    ('[[animation]]\ntarget = "box"\n[[animation.key]]\nframe = 0\nintensity = 2.0\n',
     "animation[0].key[0].intensity", "applies to lights"),
    ('[[animation]]\ntarget = "lamp"\n[[animation.key]]\nframe = 0\n'
     '[[animation]]\ntarget = "box"\n[[animation.key]]\nframe = 3\n'
     '[[animation.key]]\nframe = 2\n', "animation[1].key[1].frame", "increase"),
    ('[[animation]]\ntarget = "box"\ninterpolation = "cubic"\n[[animation.key]]\nframe = 0\n',
     "animation[0].interpolation", "linear"),
    ('[[animation]]\ntarget = "camera"\n[[animation.key]]\nframe = 0\nscale = 2\n',
     "animation[0].key[0].scale", "cannot be scaled"),
    ('[[animation]]\ntarget = "box"\nframes = [2, 5]\n[[animation.key]]\nframe = 0\n',
     "animation[0].frames", "outside"),
    ('[[animation]]\ntarget = "box"\n[[animation.key]]\nframe = 0.5\n',
     "animation[0].key[0].frame", "integer"),
])
def test_errors_name_file_key_and_line(tmp_path, text, where, what):
    p = write(tmp_path, text)
    with pytest.raises(SceneError, match=what) as e:
        load_animated(p)
    assert e.value.key == where and e.value.path == p
    lines = (BASE + text).splitlines()
    assert e.value.line is not None
    assert where.rsplit(".", 1)[-1].split("[")[0] in lines[e.value.line - 1] \
        or "[[animation" in lines[e.value.line - 1]
