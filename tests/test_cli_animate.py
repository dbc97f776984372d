"""``softocc animate``: one PNG per frame, a GIF, per-frame .npz, a summary line per frame;
bad arguments fail before any sampling (exit 2, one line)."""

from __future__ import annotations

import numpy as np
import pytest

from softocc.cli import main

SCENE = """
[camera]
eye = [0, -7, 4]
target = [0, 0, 0.5]
size = [40, 30]

[[object]]
name = "floor"
primitive = "plane"
size = [4, 4]
subdivisions = 6

[[object]]
name = "box"
primitive = "box"
extents = [0.8, 0.8, 0.8]
translate = [-1, 0, 0.4]

[[light]]
name = "lamp"
primitive = "quad"
size = [1, 1]
center = [0, 0, 4]
normal = [0, 0, -1]
intensity = 10.0

[[animation]]
target = "box"
[[animation.key]]
frame = 0
[[animation.key]]
frame = 2
translate = [1.5, 0, 0]
"""


@pytest.fixture
def scene_file(tmp_path):
    p = tmp_path / "anim.toml"
    p.write_text(SCENE)
    return p


def test_writes_frames_gif_and_vertex_data(scene_file, tmp_path, capsys):
    import imageio.v3 as iio

    out = tmp_path / "out"
    assert main(["animate", str(scene_file), "-o", str(out), "--resolution", "8", "--gif",
                 "--vertex-data", "--quiet", "--state", str(tmp_path / "s.pkl")]) == 0
    text = capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == [
        "animation.gif", *(f"frame_000{i}.{x}" for i in range(3) for x in ("npz", "png"))]
    assert "frame 0: full (first frame)" in text and "frame 1: incremental" in text
    assert "pairs reused" in text and "recomputed" in text
    assert iio.imread(out / "animation.gif").shape[:3] == (3, 30, 40)
    with np.load(out / "frame_0002.npz") as z:
        assert z["objects/box/irradiance"].shape[1:] == (1, 3)
    # Resuming from the state: frame 2 follows frame 2, unchanged.
    assert main(["animate", str(scene_file), "-o", str(out), "--resolution", "8",
                 "--frames", "2:2", "--quiet", "--state", str(tmp_path / "s.pkl")]) == 0
    assert "frame 2: unchanged" in capsys.readouterr().out


@pytest.mark.parametrize("extra, what", [
    (["--frames", "5:2"], "--frames"),
    (["--frames", "a:b"], "--frames"),
    (["--resolution", "0"], "--resolution"),
    (["--fps", "0"], "--fps"),
])
def test_bad_arguments_exit_2_with_one_line(scene_file, tmp_path, capsys, extra, what):
    assert main(["animate", str(scene_file), "-o", str(tmp_path / "o"), *extra]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and what in err
    assert not (tmp_path / "o").exists()


def test_a_scene_without_camera_needs_vertex_data(tmp_path, capsys):
    p = tmp_path / "a.toml"
    p.write_text(SCENE.split("[[object]]", 1)[0].split("[camera]")[0] + "[[object]]"
                 + SCENE.split("[[object]]", 1)[1])
    assert main(["animate", str(p), "-o", str(tmp_path / "o")]) == 2
    assert "--vertex-data" in capsys.readouterr().err
