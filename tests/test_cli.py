"""The ``softocc`` command line: render (every output option, the methods, global mode),
inspect, and bad input (exit 2, one line on stderr, no traceback)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from softocc import kernel_cache
from softocc.cli import main
from tests.helpers import camera_toml, figure_glb, lamp_toml, object_toml

SCENE = ('description = "test scene: a floor, a sheet over it, a light"\n'
         + camera_toml([0, -7, 3], [0, 0, 1.5], fov_y=50.0, size=[48, 36])
         + object_toml("floor", "plane", size=[4, 4], subdivisions=4, color=[0.5, 0.6, 0.7])
         + object_toml("sheet", "plane", size=[1, 1], center=[0, 0, 1.5]) + lamp_toml())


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



@pytest.fixture(autouse=True)
def _warm_kernel_cache(monkeypatch):
    # The first-run note depends on the user's cache, not on the test: keep it out of the
    # stderr the tests compare (test_first_run_says_it_compiles checks it).
    monkeypatch.setattr(kernel_cache, "cached_entries", lambda: 1)


def test_first_run_says_it_compiles(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(kernel_cache, "cached_entries", lambda: 0)
    assert main(["demo", "-o", str(tmp_path / "d.png"), "--size", "16"]) == 0
    err = capsys.readouterr().err
    assert "first run of this version: compiling the kernels" in err
    assert str(kernel_cache.INFO.directory) in err
    monkeypatch.setattr(kernel_cache, "cached_entries", lambda: 5)
    assert main(["demo", "-o", str(tmp_path / "d.png"), "--size", "16"]) == 0
    assert capsys.readouterr().err == ""

def test_render_every_output(scene_file, tmp_path, capsys):
    """An image and bake outputs together: sampled in global mode (a bake covers every
    vertex), the image shaded from that result; the summary says so."""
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
        assert z["counts"].sum() > 0 and str(z["mode"]) == "global"
        assert z["object_names"].tolist() == ["floor", "sheet"]
    import trimesh

    m = trimesh.load(out / "m.ply", process=False)
    assert len(m.vertices) == 25 + 4 and m.visual.vertex_colors.shape == (29, 4)
    # The summary names the mode and why, the method, every stage run and the files.
    assert ("global mode (every vertex: the default for --mesh-out / --vertex-data), "
            "method hq, R = 8") in stdout
    for stage in ("3 light frustum", "4 back faces", "5-7 per vertex"):
        assert f"stage {stage}:" in stdout
    assert "stage 1 view frustum" not in stdout
    assert "29 vertices sampled" in stdout and "(shaded from the global-mode result)" in stdout
    for f in ("v.npz", "m.ply", "img.png", "lit_map.png", "culling.png", "dv.png"):
        assert f in stdout


HIDDEN = SCENE + object_toml("aside", "plane", size=[1, 1], center=[9, 0, 0])


def test_mode_defaults_image_perspective_bake_global(tmp_path, capsys):
    """An object off screen: an image alone samples what the camera sees (perspective),
    a bake samples every vertex (global), so the off-screen plane is lit in the bake;
    --mode perspective keeps the camera's vertices only, and the off-screen plane then
    gets no light."""
    path = tmp_path / "hidden.toml"
    path.write_text(HIDDEN)
    rc, stdout, err = _run(["render", path, "-o", tmp_path / "a.png", "--resolution", 8,
                            "--quiet"], capsys)
    assert rc == 0, err
    assert "perspective mode (the vertices the camera sees), method hq" in stdout
    assert "stage 1 view frustum: objects in 3, objects out 2" in stdout
    aside = {}
    for mode in ("default", "perspective"):
        npz = tmp_path / f"{mode}.npz"
        extra = [] if mode == "default" else ["--mode", mode]
        rc, stdout, err = _run(["render", path, "--vertex-data", npz, "--resolution", 8,
                                "--quiet", *extra], capsys)
        assert rc == 0, err
        with np.load(npz) as z:
            aside[mode] = z["objects/aside/irradiance"][:, 0, 0]
            corners = z["objects/aside/positions"]
            assert str(z["mode"]) == ("global" if mode == "default" else mode)
    assert "perspective mode (the vertices the camera sees)" in stdout
    # Nothing between: the small lamp (1 x 1, radiance 10, 4 up) gives each corner of the
    # plane about 10 cos^2 / r^2.
    r2 = ((corners - [0, 0, 4]) ** 2).sum(axis=1)
    np.testing.assert_allclose(aside["default"], 10 * (16 / r2) / r2, rtol=0.01)
    assert (aside["perspective"] == 0).all()


def test_summary_counts_pairs_decided_without_drawing(scene_file, tmp_path, capsys):
    npz = tmp_path / "auto.npz"
    rc, stdout, err = _run(["render", scene_file, "--resolution", "auto", "--vertex-data",
                            npz, "--quiet"], capsys)
    assert rc == 0, err
    with np.load(npz) as z:
        known, unocc, vis = z["known"], z["unoccluded"], z["visibility"]
        queried = (z["pair_resolution"] > 0) | known
    seen = (unocc > 0) | known
    assert known.sum() > 0 and seen.sum() > (unocc > 0).sum()
    line = next(x for x in stdout.splitlines() if "vertices sampled" in x)
    assert line == (f"  29 vertices sampled; {seen.sum()} of {queried.sum()} queried "
                    f"vertex-light pairs saw their light ({known.sum()} decided without "
                    f"drawing): mean visibility {vis[seen].mean():.4f}, fully shadowed "
                    f"{(vis[seen] == 0).mean():.1%}")


def test_report_puts_compile_time_apart(scene_file, capsys):
    import argparse
    import dataclasses

    from softocc import cli
    from softocc.sampling import sample
    from softocc.scene import load

    r = sample(load(scene_file), resolution=8, mode="global")
    stats = {k: dict(v) for k, v in r.stats.items()}
    stats["5-7 per vertex"].update({"seconds": 12.5, "compile seconds": 11.25})
    stats["4 back faces"].update({"seconds": 0.01, "compile seconds": 0.0})
    args = argparse.Namespace(scene="s.toml", method="hq", resolution=8, estimator="ratio",
                              backend="soft")
    cli._report(args, dataclasses.replace(r, stats=stats), "every vertex", 13.0)
    out = capsys.readouterr().out
    assert "backend soft, seconds 12.500 (11.2 compiling kernels)" in out
    assert "skipped True, seconds 0.010\n" in out and "compile seconds" not in out


def test_warnings_are_printed_once_each(scene_file, tmp_path, capsys):
    """lq at R = 32 on the test scene: the lamp covers under 4 pixels of lq's view; the
    CLI prints sample()'s warning as one line on stderr and still succeeds."""
    rc, stdout, err = _run(["render", scene_file, "--method", "lq", "--resolution", 32,
                            "--mode", "global", "--quiet"], capsys)
    assert rc == 0
    (line,) = err.splitlines()
    assert line.startswith("softocc: warning: method 'lq': of 29 lit vertex-light pairs, ")
    assert "at R = 32 (R = " in line
    away = tmp_path / "away.toml"
    away.write_text(SCENE.replace("normal = [0, 0, -1]", "normal = [0, 0, 1]"))
    rc, stdout, err = _run(["render", away, "--resolution", 8, "--quiet"], capsys)
    assert rc == 0
    assert err.splitlines() == [
        "softocc: warning: light 'lamp' faces away from everything: every object vertex "
        "lies behind its emitting plane, so it lights nothing (check its normal, or make it "
        "two-sided)",
        "softocc: warning: the result is all zero: no vertex was sampled (stage 3: no object "
        "lies in a light's frustum)"]


def test_progress_lines_on_a_log(scene_file, capsys, monkeypatch):
    import softocc.stages.run as sampling

    monkeypatch.setattr(sampling, "PROGRESS_INTERVAL", 0.0)
    rc, stdout, err = _run(["render", scene_file, "--resolution", 8, "--mode", "global"],
                           capsys)
    assert rc == 0
    assert err.splitlines()[-1].startswith("sampling (hq): 29/29 jobs (100%), ")


@pytest.mark.parametrize("method", ["hq", "lq", "lq5"])
def test_render_methods_and_global_mode(scene_file, tmp_path, capsys, method):
    npz = tmp_path / f"{method}.npz"
    rc, stdout, err = _run(["render", scene_file, "--method", method, "--resolution", 16,
                            "--mode", "global", "--vertex-data", npz, "--mesh-out",
                            tmp_path / "m.glb", "--quiet"], capsys)
    assert rc == 0, err
    assert f"global mode (every vertex), method {method}, R = 16" in stdout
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
    assert "material 'floor': color [0.5, 0.6, 0.7], texture no, not emissive, used by 1" in out
    assert len(lines) == 7  # a TOML scene: no notes, no up axis of its own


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


def test_argument_errors_fail_before_sampling(scene_file, tmp_path, capsys, monkeypatch):
    """What the arguments (and the loaded scene) show fails at once: exit 2, one line,
    and sample() never runs."""
    def never(*args, **kw):
        raise AssertionError("sample() ran")

    monkeypatch.setattr("softocc.sampling.sample", never)
    nocam = tmp_path / "nocam.toml"
    nocam.write_text(_no_camera(SCENE))
    a_file = tmp_path / "file.txt"
    a_file.write_text("")
    cases = [
        (["--bounces", "100"], "--bounces must lie in [0, 64] or be 'auto', got 100"),
        (["--bounces", "-1"], "--bounces"),
        (["--exposure", "0"], "--exposure must be a positive number"),
        (["--debug-vertex", "x", tmp_path / "d.png"], "INDEX must be an integer"),
        (["--mesh-out", tmp_path / "m.obj"], "--mesh-out"),
        (["--mesh-out", tmp_path / "m"], ".ply or .glb or .gltf"),
        (["--vertex-data", tmp_path / "v.csv"], "ending in .npz"),
        (["-o", tmp_path / "img.exr"], "-o"),
        (["-o", tmp_path / "no" / "such" / "img.png"], "no such directory"),
        (["--mesh-out", a_file / "m.ply"], "file.txt is not a directory"),
        (["--vertex-data", tmp_path / "d.npz" / "x.npz"], "no such directory"),
        (["--debug-views", a_file], "not a directory"),
        (["--debug-views", a_file / "views"], f"{a_file} is not a directory"),
        (["-o", tmp_path], "expected a file ending in"),
    ]
    (tmp_path / "dir.png").mkdir()
    cases.append((["-o", tmp_path / "dir.png"], "is a directory"))
    for extra, match in cases:
        _bad(["render", scene_file, "--quiet", *extra], capsys, match)
    _bad(["render", nocam, "--quiet", "-o", tmp_path / "y.png"], capsys,
         "rendering an image (-o, --debug-views) needs a [camera]")
    _bad(["render", nocam, "--quiet", "--vertex-data", tmp_path / "v.npz", "--debug-views",
          tmp_path / "views"], capsys, "needs a [camera]")
    assert not (tmp_path / "views").exists() and not (tmp_path / "v.npz").exists()


def test_unwritable_output_directory_fails_before_sampling(scene_file, tmp_path, capsys,
                                                         monkeypatch):
    import os

    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    if os.access(locked, os.W_OK):  # root writes anyway: let os.access say what it would
        real = os.access
        monkeypatch.setattr(os, "access", lambda p, mode: Path(p) != locked and real(p, mode))
    try:
        for option, name in (("-o", "a.png"), ("--mesh-out", "a.glb"),
                             ("--vertex-data", "a.npz"), ("--debug-views", "views")):
            _bad(["render", scene_file, "--quiet", option, locked / name], capsys,
                 f"{option} {locked / name}: directory {locked} is not writable")
    finally:
        locked.chmod(0o700)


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


# ---------------------------------------------------------------------------------------
# Model files without a TOML.



def test_render_bare_model_to_an_image(tmp_path, capsys):
    from skimage.io import imread

    f = figure_glb(tmp_path)
    png = tmp_path / "figure.png"
    rc, out, err = _run(["render", f, "-o", png, "--resolution", 8, "--quiet"], capsys)
    assert rc == 0, err
    assert f"{f}: up axis y (the default for .glb files): rotated +y -> +z" in out
    assert "added the default area light 'default_light'" in out
    assert "added the default camera: a three-quarter view" in out and "640x480" in out
    assert "perspective mode" in out
    img = imread(png)
    assert img.shape == (480, 640, 3)
    # The camera looks at the model's centre: the middle of the image shows it, lit.
    assert img[230:250, 310:330].min() > 0 and img[0:10, 0:10].max() == 0


def test_render_model_floor_shadows_and_global_bake(tmp_path, capsys):
    f = figure_glb(tmp_path)
    npz = tmp_path / "v.npz"
    rc, out, err = _run(["render", f, "--floor", "--resolution", 16, "--quiet",
                         "--vertex-data", npz], capsys)
    assert rc == 0, err
    assert "added the floor 'floor': 4 x 4 at z = 0" in out and "global mode" in out
    assert "default camera" not in out  # a bake gets no camera: every vertex is sampled
    with np.load(npz) as z:
        p, n, e = z["positions"], z["normals"], z["irradiance"].sum(axis=(1, 2))
    floor = (np.abs(p[:, 2]) < 1e-9) & (n[:, 2] > 0.999)
    assert floor.sum() == 65 * 65
    d = np.linalg.norm(p[:, :2], axis=1)
    under = floor & (np.abs(p[:, 0]) <= 0.25) & (np.abs(p[:, 1]) <= 0.1)
    far = floor & (d > 1.0) & (d < 1.5)
    assert under.any() and far.any()
    assert e[under].max() < 0.05 * e[far].min()  # the figure's contact shadow


def _lamp_room(tmp_path: Path) -> Path:
    """An OBJ + MTL: a textured floor, a crate and a 'lamp_panel' with no emission."""
    import skimage.io

    skimage.io.imsave(tmp_path / "wood.png", np.zeros((4, 8, 3), np.uint8),
                      check_contrast=False)
    (tmp_path / "room.mtl").write_text("newmtl wood\nKd 0.6 0.4 0.2\nmap_Kd wood.png\n"
                                       "newmtl white\nKd 1 1 1\n")
    (tmp_path / "room.obj").write_text(
        "mtllib room.mtl\n"
        "o floor\nv -2 0 -2\nv 2 0 -2\nv 2 0 2\nv -2 0 2\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
        "usemtl wood\nf 1/1 4/4 3/3 2/2\n"
        "o crate\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nusemtl white\n"
        "f 5 6 8\nf 5 7 6\nf 5 8 7\nf 6 7 8\n"
        "o lamp_panel\nv -0.5 3 -0.5\nv 0.5 3 -0.5\nv 0.5 3 0.5\nv -0.5 3 0.5\n"
        "usemtl white\nf 9 10 11 12\n")
    return tmp_path / "room.obj"


def test_inspect_model_without_lights(tmp_path, capsys):
    f = _lamp_room(tmp_path)
    rc, out, err = _run(["inspect", f], capsys)
    assert rc == 0, err
    assert out.startswith(f"{f}: 3 objects, 1 lights, mode global, bounds ")
    assert "note: up axis y (the default for .obj files): rotated +y -> +z" in out
    assert "note: no light in the model: added the default area light" in out
    assert "light_pattern" in out and "Ke r g b" in out  # how to mark the model's own
    assert "object 'floor_wood': 4 vertices, 2 triangles, material 'wood', bounds " \
        "[-2.0, -2.0, 0.0] .. [2.0, 2.0, 0.0]" in out  # y-up: the floor lies in z = 0
    assert "object 'lamp_panel_white': 4 vertices, 2 triangles" in out
    assert "material 'wood': color [0.6, 0.4, 0.2], texture yes (8x4), not emissive, " \
        "used by 1" in out
    assert "material 'white': color [1.0, 1.0, 1.0], texture no, not emissive, used by 2" in out
    assert "light 'default_light': area" in out
    assert "camera: none (global mode; render -o frames the model" in out
    # The names found, a pattern picks the lamp; its kind and cone from the options.
    rc, out, err = _run(["inspect", f, "--light-pattern", "^lamp", "--light-kind", "spot",
                         "--light-angle", "50"], capsys)
    assert rc == 0, err
    assert "note: lights matching light_pattern '^lamp': 'lamp_panel_white'" in out
    assert "light 'lamp_panel_white': spot, angle 50, intensity 1, area 1, centre " \
        "[0.0, 0.0, 3.0], normal [0.0, 0.0, -1.0]" in out
    assert "default_light" not in out
    # --up z keeps the file's coordinates: the floor stands in y = 0.
    rc, out, err = _run(["inspect", f, "--up", "z", "--floor"], capsys)
    assert rc == 0, err
    assert "note: up axis z (given): coordinates as stored" in out
    assert "bounds [-2.0, 0.0, -2.0] .. [2.0, 0.0, 2.0]" in out
    assert "note: added the floor 'floor': 16 x 16 at z = -2" in out


def test_model_options_errors(tmp_path, scene_file, capsys):
    f = _lamp_room(tmp_path)
    _bad(["inspect", f, "--light-kind", "spot"], capsys, "light_angle: a spot light needs")
    _bad(["render", scene_file, "--floor", "--quiet"], capsys, "apply to model files")
    _bad(["render", scene_file, "--up", "y", "--quiet"], capsys, "apply to model files")
    with pytest.raises(SystemExit):
        main(["inspect", str(f), "--up", "x"])
    assert "invalid choice: 'x'" in capsys.readouterr().err
    cut = tmp_path / "cut.obj"
    cut.write_text(f.read_text().rsplit(" ", 2)[0])  # the last face cut to two vertices
    _bad(["render", cut, "--quiet"], capsys, "cut.obj: line 29: the file is truncated: it "
         "ends in the incomplete statement 'f 9 10'")
