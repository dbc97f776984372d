"""``softocc animate``: one PNG per frame, a GIF, per-frame .npz, a summary line per frame;
bad arguments fail before any sampling (exit 2, one line)."""

from __future__ import annotations

import numpy as np
import pytest

from softocc.cli import main
from tests.helpers import camera_toml, lamp_toml, object_toml

SCENE = (camera_toml([0, -7, 4], [0, 0, 0.5], size=[40, 30])
         + object_toml("floor", "plane", size=[4, 4], subdivisions=6)
         + object_toml("box", "box", extents=[0.8, 0.8, 0.8], translate=[-1, 0, 0.4])
         + lamp_toml() + """
[[animation]]
target = "box"
[[animation.key]]
frame = 0
[[animation.key]]
frame = 2
translate = [1.5, 0, 0]
""")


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


def test_mp4_has_every_frame_in_order(scene_file, tmp_path):
    import imageio.v2 as iio2
    import imageio.v3 as iio

    out = tmp_path / "out"
    # 40 x 30 frames (even); the frames differ as the box slides across the lit floor.
    assert main(["animate", str(scene_file), "-o", str(out), "--resolution", "8", "--mp4",
                 "--quiet"]) == 0
    pngs = [iio.imread(out / f"frame_000{i}.png")[..., :3].astype(float) for i in range(3)]
    with iio2.get_reader(out / "animation.mp4") as r:
        movie = [f.astype(float) for f in r]
    assert len(movie) == 3 and movie[0].shape == (30, 40, 3)
    # H.264 is lossy: each movie frame is nearest to its own PNG, not another frame's.
    for i, f in enumerate(movie):
        err = [np.abs(f - p).mean() for p in pngs]
        assert int(np.argmin(err)) == i and err[i] < 6.0, err


def test_frames_are_padded_to_even_sizes():
    from softocc.cli_animate import _even

    img = np.arange(3 * 5 * 4, dtype=np.uint8).reshape(3, 5, 4)
    e = _even(img)
    assert e.shape == (4, 6, 3)
    assert (e[:3, :5] == img[..., :3]).all()
    assert (e[3, :5] == img[2, :, :3]).all() and (e[:3, 5] == img[:, 4, :3]).all()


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
