"""The ``softocc`` command line: render (every output option, the methods, global mode),
inspect, and bad input (exit 2, one line on stderr, no traceback)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from softocc.cli import main

SCENE = """
description = "test scene: a floor, a sheet over it, a light"

[camera]
eye = [0, -7, 3]
target = [0, 0, 1.5]
fov_y = 50.0
size = [48, 36]

[[object]]
name = "floor"
primitive = "plane"
size = [4, 4]
subdivisions = 4
color = [0.5, 0.6, 0.7]

[[object]]
name = "sheet"
primitive = "plane"
size = [1, 1]
center = [0, 0, 1.5]

[[light]]
name = "lamp"
primitive = "quad"
size = [1, 1]
center = [0, 0, 4]
normal = [0, 0, -1]
intensity = 10.0
"""


def _no_camera(text: str) -> str:
    head, rest = text.split("[camera]")
    return head + rest[rest.index("[[object]]"):]


@pytest.fixture
def scene_file(tmp_path) -> Path:
    p = tmp_path / "scene.toml"
    p.write_text(SCENE)
    return p


def _run(argv, capsys):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_render_every_output(scene_file, tmp_path, capsys):
    from skimage.io import imread

    out = tmp_path / "out"
    out.mkdir()
    rc, stdout, err = _run(["render", scene_file, "-o", out / "img.png", "--resolution", 8,
                            "--vertex-data", out / "v.npz", "--mesh-out", out / "m.ply",
                            "--debug-views", out / "dbg", "--debug-vertex", 0,
                            out / "dv.png", "--quiet"], capsys)
    assert rc == 0, err
    assert err == ""
    img = imread(out / "img.png")
    assert img.shape == (36, 48, 3) and img.dtype == np.uint8
    for name in ("lit_map.png", "culling.png"):
        assert imread(out / "dbg" / name).shape[:2] == (36, 48)
    dv = imread(out / "dv.png")
    assert dv.shape[:2] == (256, 256)
    with np.load(out / "v.npz") as z:
        assert z["counts"].shape == (29, 1) and z["light_names"].tolist() == ["lamp"]
        assert (z["visibility"] >= 0).all() and (z["visibility"] <= 1).all()
        assert z["counts"].sum() > 0
    import trimesh

    m = trimesh.load(out / "m.ply", process=False)
    assert len(m.vertices) == 25 + 4 and m.visual.vertex_colors.shape == (29, 4)
    # The summary names the mode, method, every stage and the files.
    assert "perspective mode, method hq, R = 8" in stdout
    for stage in ("1 view frustum", "2 view occlusion", "3 light frustum", "4 back faces",
                  "5-7 per vertex"):
        assert f"stage {stage}:" in stdout
    assert "29 vertices sampled" in stdout
    for f in ("v.npz", "m.ply", "img.png", "lit_map.png", "culling.png", "dv.png"):
        assert f in stdout


@pytest.mark.parametrize("method", ["hq", "lq", "lq5"])
def test_render_methods_and_global_mode(scene_file, tmp_path, capsys, method):
    npz = tmp_path / f"{method}.npz"
    rc, stdout, err = _run(["render", scene_file, "--method", method, "--resolution", 16,
                            "--mode", "global", "--vertex-data", npz, "--mesh-out",
                            tmp_path / "m.glb", "--quiet"], capsys)
    assert rc == 0, err
    assert f"global mode, method {method}, R = 16" in stdout
    assert "stage 1 view frustum" not in stdout and "skipped True" in stdout
    with np.load(npz) as z:
        assert z["counts"].shape == (29, 1)  # one light: one column for every method
        assert z["light_names"].tolist() == ["lamp"]
    assert (tmp_path / "m.glb").stat().st_size > 0


def test_render_auto_resolution_weighted_ratio(scene_file, tmp_path, capsys):
    npz = tmp_path / "auto.npz"
    rc, stdout, err = _run(["render", scene_file, "--resolution", "auto", "--tolerance",
                            "0.003", "--estimator", "weighted_ratio", "--mode", "global",
                            "--vertex-data", npz, "--quiet"], capsys)
    assert rc == 0, err
    assert "R = auto, estimator weighted_ratio" in stdout and "jobs per resolution" in stdout
    with np.load(npz) as z:
        assert str(z["resolution"]) == "auto" and str(z["estimator"]) == "weighted_ratio"
        drawn = z["pair_resolution"][z["pair_resolution"] > 0]
        assert drawn.size and set(drawn.tolist()) <= {4, 8, 16, 32, 64, 128, 256}


def test_render_image_with_lq(scene_file, tmp_path, capsys):
    rc, _, err = _run(["render", scene_file, "--method", "lq", "--resolution", 8, "-o",
                       tmp_path / "lq.png", "--quiet", "--exposure", "2"], capsys)
    assert rc == 0, err
    assert (tmp_path / "lq.png").is_file()


def test_inspect_lists_objects_lights_and_camera(scene_file, capsys):
    rc, out, err = _run(["inspect", scene_file], capsys)
    assert rc == 0 and err == ""
    lines = out.splitlines()
    assert lines[0].startswith(f"{scene_file}: 2 objects, 1 lights, mode perspective")
    assert "object 'floor': 25 vertices, 32 triangles" in out
    assert "object 'sheet': 4 vertices, 2 triangles" in out
    assert "light 'lamp': area, angle 180, intensity 10, area 1, centre [0.0, 0.0, 4.0]" in out
    assert "normal [0.0, 0.0, -1.0]" in out
    assert "camera: eye [0.0, -7.0, 3.0]" in out and "size [48, 36]" in out
    assert len(lines) == 5


def _bad(argv, capsys, match: str) -> None:
    rc, _, err = _run(argv, capsys)
    assert rc == 2
    assert "Traceback" not in err
    assert err.endswith("\n") and err.count("\n") == 1, err
    assert err.startswith("softocc: error: ")
    assert match in err, err


def test_bad_input_exits_2_with_one_line(scene_file, tmp_path, capsys):
    _bad(["render", tmp_path / "missing.toml"], capsys, "missing.toml: no such scene file")
    _bad(["inspect", tmp_path / "missing.toml"], capsys, "no such scene file")
    bad = tmp_path / "malformed.toml"
    bad.write_text("[[object]]\nname = \n")
    _bad(["render", bad], capsys, "malformed.toml")
    unknown = tmp_path / "unknown.toml"
    unknown.write_text(SCENE.replace('color = [0.5, 0.6, 0.7]', 'colour = [0.5, 0.6, 0.7]'))
    _bad(["render", unknown], capsys, "colour")
    _bad(["inspect", unknown], capsys, "unknown key 'colour'")
    for res in ("0", "5000", "-3"):
        _bad(["render", scene_file, "--resolution", res, "--quiet"], capsys, "--resolution")
    _bad(["render", scene_file, "--resolution", "auto", "--tolerance", "2", "--quiet"], capsys,
         "--tolerance")
    _bad(["render", scene_file, "--resolution", "4", "--quiet", "--debug-vertex", "1000",
          tmp_path / "x.png"], capsys, "out of range")
    _bad(["render", scene_file, "--resolution", "4", "--quiet", "--debug-vertex", "one",
          tmp_path / "x.png"], capsys, "INDEX must be an integer")
    assert not (tmp_path / "x.png").exists()
    nocam = tmp_path / "nocam.toml"
    nocam.write_text(_no_camera(SCENE))
    _bad(["render", nocam, "--resolution", "4", "--quiet", "-o", tmp_path / "y.png"], capsys,
         "needs a [camera]")
    _bad(["render", nocam, "--resolution", "4", "--quiet", "--debug-views", tmp_path / "d"],
         capsys, "needs a [camera]")
    _bad(["render", nocam, "--mode", "perspective", "--quiet"], capsys, "camera")
    assert not (tmp_path / "y.png").exists()
    # Options for model files are refused for TOML scenes.
    _bad(["render", scene_file, "--light-pattern", "lamp", "--quiet"], capsys, "model files")


def test_argparse_errors_exit_2_without_traceback(scene_file, capsys):
    for argv in (["render", str(scene_file), "--resolution", "abc"],
                 ["render", str(scene_file), "--method", "mq"], ["frobnicate"]):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 2
        err = capsys.readouterr().err
        assert "Traceback" not in err and "error:" in err.splitlines()[-1]


def test_global_scene_without_camera_renders_data(tmp_path, capsys):
    nocam = tmp_path / "nocam.toml"
    nocam.write_text(_no_camera(SCENE))
    rc, out, err = _run(["render", nocam, "--resolution", "8", "--quiet", "--vertex-data",
                         tmp_path / "g.npz", "--debug-vertex", "0", tmp_path / "dv.png"], capsys)
    assert rc == 0, err
    assert "global mode" in out and (tmp_path / "g.npz").is_file()
    assert (tmp_path / "dv.png").is_file()


def test_console_script_subprocess(scene_file, tmp_path):
    exe = shutil.which("softocc", path=str(Path(sys.executable).parent))
    assert exe is not None, "the softocc console script is not installed next to python"
    p = subprocess.run([exe, "inspect", str(scene_file)], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    assert "light 'lamp'" in p.stdout
    p = subprocess.run([exe, "render", str(tmp_path / "nope.toml")], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 2
    assert p.stderr.strip() == f"softocc: error: {tmp_path / 'nope.toml'}: no such scene file"
    assert p.stdout == ""


def test_demo(tmp_path, capsys):
    png = tmp_path / "demo.png"
    rc, out, err = _run(["demo", "-o", png, "--size", 64], capsys)
    assert rc == 0, err
    assert out.startswith("samples passed: ") and str(png) in out
    assert png.is_file()
    _bad(["demo", "-o", png, "--size", 4], capsys, "--size")
