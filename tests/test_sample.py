"""``softocc.sample``: argument checking, the stats of every stage, SampleResult.save_npz,
determinism (runs, thread counts), and the moderngl backend giving the same counts."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import softocc
from softocc.sampling import SampleResult, sample
from tests.stages import box, camera, plane, quad_light, scene

ROOT = Path(__file__).resolve().parents[1]

TIMES = {"seconds", "compile seconds"}
STAGE_KEYS = {
    "1 view frustum": {"objects in", "objects out", "lights in", "lights out", *TIMES},
    "2 view occlusion": {"objects in", "objects out", "queries", *TIMES},
    "3 light frustum": {"objects in", "objects out", "occluders", *TIMES},
    "4 back faces": {"faces in", "faces out", "vertices out", "skipped", *TIMES},
    "5-7 per vertex": {"vertices in", "vertex-light pairs lit", "vertex-light pairs unlit",
                       "jobs", "queries", "estimator",
                       "queries known without drawing", "occluder_draws", "hq fallbacks",
                       "fragments", "occluders", "c_deg",
                       "resolution", "backend", "reused", "jobs per resolution", "auto",
                       "distributed", "query seconds", "setup seconds", "result seconds",
                       *TIMES},
}


def small_scene(with_camera: bool = True):
    floor = plane("floor", (4, 4), subdivisions=4)
    occ = box("occ", (1, 1, 0.5), center=(0.3, 0.2, 1.5))
    lights = [quad_light("light", (1, 1), center=(0, 0, 4)),
              quad_light("side", (0.5, 0.5), center=(3, 0, 1), normal=(-1, 0, -0.5))]
    cam = camera((0, -5, 3), (0, 0, 0), size=(32, 24)) if with_camera else None
    return scene([floor, occ], lights, cam)


@pytest.fixture(scope="module")
def results():
    scn = small_scene()
    return scn, {m: sample(scn, method=m, resolution=12) for m in ("hq", "lq", "lq5")}


def test_stats_structure_perspective(results):
    scn, res = results
    for method, r in res.items():
        assert list(r.stats) == list(STAGE_KEYS), method
        for stage, keys in STAGE_KEYS.items():
            assert set(r.stats[stage]) == keys, (method, stage)
            assert 0 <= r.stats[stage]["compile seconds"] <= r.stats[stage]["seconds"]
        s = r.stats["5-7 per vertex"]
        assert s["resolution"] == 12 and s["backend"] == "soft"
        assert s["vertices in"] == r.stats["4 back faces"]["vertices out"] == r.sampled.sum()
        assert s["vertex-light pairs lit"] == (r.unshadowed[..., 0] > 0).sum()
        # Chained counts: what leaves a stage enters the next.
        assert r.stats["2 view occlusion"]["objects in"] == r.stats["1 view frustum"][
            "objects out"]
        assert r.stats["3 light frustum"]["objects in"] == r.stats["2 view occlusion"][
            "objects out"]
    hq, lq, lq5 = res["hq"].stats["5-7 per vertex"], res["lq"].stats["5-7 per vertex"], \
        res["lq5"].stats["5-7 per vertex"]
    # hq: one job per lit (vertex, light) pair, two queries per job.
    assert hq["jobs"] == hq["vertex-light pairs lit"]
    # Two queries per job, less the second query of jobs no occluder's bounds reach.
    assert hq["queries"] + hq["queries known without drawing"] == 2 * hq["jobs"]
    assert hq["hq fallbacks"] == 0
    # Fragments counted: every query's result, occluded and unoccluded.
    assert hq["fragments"] == int(res["hq"].counts.sum() + res["hq"].unoccluded.sum()) > 0
    # lq: one job per vertex that sees any light, two queries per job.
    lit_any = (res["hq"].unshadowed[..., 0] > 0).any(axis=1).sum()
    assert lq["jobs"] == lit_any
    assert lq["queries"] + lq["queries known without drawing"] == 2 * lq["jobs"]
    # lq5: a query pair per light per camera job, plus the hq fallbacks' pairs.
    assert lq5["queries"] + lq5["queries known without drawing"] == \
        2 * (lq5["jobs"] - lq5["hq fallbacks"]) * 2 \
        + 2 * lq5["hq fallbacks"]


def test_stats_structure_global():
    r = sample(small_scene(with_camera=False), resolution=8)
    assert r.mode == "global"
    assert list(r.stats) == ["3 light frustum", "4 back faces", "5-7 per vertex"]
    assert r.stats["4 back faces"]["skipped"] is True
    s = r.stats["5-7 per vertex"]
    assert s["queries"] + s["queries known without drawing"] == 2 * s["jobs"]
    # Every unique vertex is sampled: 25 floor + 24 box.
    assert r.sampled.all() and len(r.positions) == 49
    np.testing.assert_array_equal(r.culled_by, [0, 0])


def test_result_fields(results):
    scn, res = results
    r = res["hq"]
    V = len(r.positions)
    assert r.positions.shape == r.normals.shape == (V, 3)
    assert r.sampled.shape == (V,) and r.sampled.dtype == bool
    assert [len(k) for k in r.object_vertices] == [len(o.positions) for o in scn.objects]
    for k, o in enumerate(scn.objects):
        np.testing.assert_array_equal(r.positions[r.object_vertices[k]], o.positions)
        np.testing.assert_array_equal(r.normals[r.object_vertices[k]], o.normals)
    assert r.culled_by.shape == (2,) and r.light_names == ["light", "side"]
    assert r.mode == "perspective"
    with np.errstate(invalid="ignore"):
        np.testing.assert_array_equal(r.visibility, np.where(
            r.unoccluded > 0, r.counts / np.maximum(r.unoccluded, 1), 0.0))


@pytest.mark.parametrize("kwargs, match", [
    ({"method": "mq"}, "unknown method"),
    ({"occluders": "some"}, "occluders"),
    ({"resolution": 0}, "resolution"),
    ({"resolution": 4097}, "resolution"),
    ({"resolution": 8.0}, "resolution"),
    ({"resolution": True}, "resolution"),
    ({"mode": "orthographic"}, "mode"),
    ({"c_deg": 0.0}, "c_deg"),
    ({"c_deg": 90.0}, "c_deg"),
])
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        sample(small_scene(), **kwargs)


def test_perspective_mode_needs_a_camera():
    with pytest.raises(ValueError, match="camera"):
        sample(small_scene(with_camera=False), mode="perspective")


def test_nothing_in_view():
    """A camera looking up, away from the floor: stage 1 culls everything; every method
    returns empty counts and the images are only the light and background."""
    from softocc import shade

    floor = plane("floor", (4, 4), subdivisions=2)
    cam = camera((0, 0, 1), (0, 0, 5), up=(0, 1, 0), size=(16, 16))
    scn = scene([floor], [quad_light("light", (1, 1), center=(0, 0, 4))], cam)
    for method in ("hq", "lq", "lq5"):
        with pytest.warns(UserWarning, match=r"all zero: no vertex was sampled \(stage 1: "
                          r"the camera sees no object\)"):
            r = sample(scn, method=method, resolution=8)
        np.testing.assert_array_equal(r.culled_by, [1])
        assert not r.sampled.any() and r.stats["5-7 per vertex"]["jobs"] == 0
        assert r.counts.shape == (9, 1) and not r.counts.any() and not r.irradiance.any()
        img = shade.render(scn, r)
        assert {tuple(c) for c in img.reshape(-1, 3)} == {(0, 0, 0), (188, 188, 188)}


def test_save_npz_writes_the_named_arrays(results, tmp_path):
    _, res = results
    for method, r in res.items():
        path = r.save_npz(tmp_path / f"{method}.npz")
        assert path == tmp_path / f"{method}.npz" and path.is_file()
        with np.load(path) as z:
            arrays = ("positions", "normals", "sampled", "counts", "unoccluded", "visibility",
                      "irradiance", "unshadowed", "pair_resolution", "known")
            # lq's visibility is its weighted sums' fraction whatever the estimator.
            if method == "lq":
                arrays += ("weighted", "weighted_unoccluded")
            assert set(z.files) == {*arrays, "light_names", "method", "estimator",
                                    "resolution", "mode", "backend", "version", "stats"}
            for key in arrays:
                np.testing.assert_array_equal(z[key], getattr(r, key))
                assert z[key].dtype == getattr(r, key).dtype
            assert z["light_names"].tolist() == r.light_names
            assert (str(z["method"]), str(z["estimator"]), str(z["resolution"])) == \
                (method, "ratio", "12")
            assert (str(z["mode"]), str(z["backend"]), str(z["version"])) == \
                ("perspective", "soft", softocc.__version__)
            stats = json.loads(str(z["stats"]))
            assert stats["5-7 per vertex"]["jobs"] == r.stats["5-7 per vertex"]["jobs"] > 0
    w = sample(small_scene(with_camera=False), resolution=8, estimator="weighted_ratio")
    with np.load(w.save_npz(tmp_path / "w.npz")) as z:
        np.testing.assert_array_equal(z["weighted"], w.weighted)
        np.testing.assert_array_equal(z["weighted_unoccluded"], w.weighted_unoccluded)
        assert str(z["estimator"]) == "weighted_ratio"
    assert isinstance(res["hq"], SampleResult)


def test_save_npz_per_object_round_trip(tmp_path):
    """With the scene, save_npz writes each object's data in its own vertex order: its
    positions, normals and faces as the scene has them, and every per-row array gathered
    through object_vertices (the floor and the box share no row; the box's 24 vertices
    are 24 rows)."""
    scn = small_scene(with_camera=False)
    r = sample(scn, resolution=8, estimator="weighted_ratio")
    path = r.save_npz(tmp_path / "bake.data", scn)  # any name, kept as given
    assert path.name == "bake.data"
    with np.load(path) as z:
        assert z["object_names"].tolist() == ["floor", "occ"]
        for k, o in enumerate(scn.objects):
            key = f"objects/{o.name}/"
            np.testing.assert_array_equal(z[key + "positions"], o.positions)
            np.testing.assert_array_equal(z[key + "normals"], o.normals)
            np.testing.assert_array_equal(z[key + "faces"], o.triangles)
            rows = r.object_vertices[k]
            np.testing.assert_array_equal(z[key + "rows"], rows)
            assert z[key + "irradiance"].shape == (len(o.positions), 2, 3)
            assert z[key + "visibility"].shape == (len(o.positions), 2)
            for a in ("irradiance", "visibility", "counts", "unoccluded", "unshadowed",
                      "sampled", "known", "pair_resolution", "weighted",
                      "weighted_unoccluded"):
                np.testing.assert_array_equal(z[key + a], getattr(r, a)[rows])
        # The floor's lit centre and the box's top corner: real light, in linear units.
        floor_irr = z["objects/floor/irradiance"].sum(axis=(1, 2))
        assert (floor_irr > 0).any() and (z["objects/occ/irradiance"] > 0).any()
        assert str(z["mode"]) == "global"
    with pytest.raises(ValueError, match="not the ones this result"):
        r.save_npz(tmp_path / "x.npz", scene(scn.objects[:1], scn.lights))


def test_progress_lines_with_total_and_eta_when_not_a_terminal(capsys, monkeypatch):
    """stderr is no terminal under capsys: plain lines (no carriage return) with the
    jobs done of the total and an ETA; the last line has every job, auto's jobs decided
    without drawing included."""
    import softocc.stages.run as sampling

    monkeypatch.setattr(sampling, "PROGRESS_INTERVAL", 0.0)
    scn = small_scene(with_camera=False)
    for kw in ({"resolution": 8, "chunk": 10}, {"resolution": "auto", "tolerance": 0.01}):
        r = sample(scn, progress=True, **kw)
        err = capsys.readouterr().err
        assert "\r" not in err
        lines = err.splitlines()
        assert len(lines) >= 2 and all(x.startswith("sampling (hq): ") for x in lines)
        total = r.stats["5-7 per vertex"]["vertex-light pairs lit"]
        assert f"{total}/{total} jobs (100%)" in lines[-1] and "ETA" in lines[-1]
        if kw["resolution"] == 8:
            assert lines[0].split(": ")[1].startswith(f"10/{total} jobs")
    # Quiet by default.
    sample(scn, resolution=8)
    assert capsys.readouterr().err == ""


def test_progress_bar_on_a_terminal(monkeypatch):
    """On a terminal: tqdm's bar, redrawn in place, with the total and an ETA (a run this
    short shows only its first frame: tqdm redraws at most every 0.1 s)."""
    import io
    import sys

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    term = Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    r = sample(small_scene(with_camera=False), resolution=8, progress=True)
    total = r.stats["5-7 per vertex"]["jobs"]
    frames = term.getvalue().split("\r")
    assert any(f.startswith("sampling (hq): ") and f"| 0/{total} [00:00<" in f
               for f in frames), frames


def test_stage_clock_separates_compiling_from_running():
    """_lap's "compile seconds" is the time numba spent compiling in the stage: a new
    kernel's first call compiles, its second call does not."""
    import numba

    from softocc.sampling import _clock, _lap

    @numba.njit
    def fresh(x):
        return x * 3 + 1

    t = _clock()
    assert fresh(2) == 7
    first = _lap(t)
    t = _clock()
    assert fresh(3) == 10
    second = _lap(t)
    assert 0 < first["compile seconds"] <= first["seconds"]
    assert second["compile seconds"] == 0.0


def test_softocc_sample_is_the_function_on_every_access():
    """BUG: ``softocc.sample`` is resolved by the package's ``__getattr__``, which imports
    the submodule ``softocc.sample``; importing it binds the *module* as the package's
    attribute ``sample``, so the second ``softocc.sample`` is the module and calling it
    raises "TypeError: 'module' object is not callable"."""
    code = ("import softocc\n"
            "first = softocc.sample\n"
            "second = softocc.sample\n"
            "print(callable(first), callable(second))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, timeout=120, check=True).stdout.split()
    assert out == ["True", "True"]


def _digest(r: SampleResult) -> str:
    h = hashlib.sha256()
    for a in (r.positions, r.normals, r.sampled, r.counts, r.unoccluded, r.visibility,
              r.irradiance, r.culled_by):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


SCRIPT = r"""
import json, sys
import numba
sys.path.insert(0, {root!r})
from tests.test_sample import _digest, small_scene
from softocc.sampling import sample
scn = small_scene()
out = {{"threads": numba.get_num_threads()}}
for m in ("hq", "lq", "lq5"):
    out[m] = _digest(sample(scn, method=m, resolution=12))
print(json.dumps(out))
"""


def test_deterministic_across_runs_and_thread_counts(results):
    scn, res = results
    again = {m: _digest(sample(scn, method=m, resolution=12)) for m in res}
    assert again == {m: _digest(r) for m, r in res.items()}
    seen = []
    for threads in ("1", "2"):
        env = dict(os.environ, NUMBA_NUM_THREADS=threads)
        p = subprocess.run([sys.executable, "-c", SCRIPT.format(root=str(ROOT))], env=env,
                           capture_output=True, text=True, cwd=ROOT, timeout=300)
        assert p.returncode == 0, p.stderr[-2000:]
        out = json.loads(p.stdout.strip().splitlines()[-1])
        assert out.pop("threads") == int(threads)
        seen.append(out)
    assert seen[0] == seen[1] == again


def test_chunking_and_progress_do_not_change_results(results):
    scn, res = results
    for method, r in res.items():
        c = sample(scn, method=method, resolution=12, chunk=7, progress=True)
        assert _digest(c) == _digest(r), method
        for key in ("jobs", "queries", "occluder_draws", "hq fallbacks"):
            assert c.stats["5-7 per vertex"][key] == r.stats["5-7 per vertex"][key]


def _moderngl_ok() -> bool:
    import softocc

    try:
        softocc.create_context(8, 8, backend="moderngl")
    except Exception:
        return False
    return True


def test_moderngl_backend_gives_identical_counts(results):
    if not _moderngl_ok():
        if os.environ.get("CI") == "true":
            pytest.fail("softocc.create_context(8, 8, backend='moderngl') failed on CI")
        pytest.skip("no moderngl context on this machine")
    scn, res = results
    for method in ("hq", "lq5"):
        gl = sample(scn, method=method, resolution=12, backend="moderngl")
        soft = res[method]
        np.testing.assert_array_equal(gl.culled_by, soft.culled_by)
        np.testing.assert_array_equal(gl.sampled, soft.sampled)
        np.testing.assert_array_equal(gl.counts, soft.counts)
        np.testing.assert_array_equal(gl.unoccluded, soft.unoccluded)
        assert gl.stats["5-7 per vertex"]["backend"] == "moderngl"
        assert gl.stats["5-7 per vertex"]["jobs"] == soft.stats["5-7 per vertex"]["jobs"]


def test_receivers_samples_only_the_named_objects_and_the_others_still_shadow():
    scn = small_scene(with_camera=False)
    full = sample(scn, resolution=12)
    part = sample(scn, resolution=12, receivers=["floor"])
    floor_rows = np.unique(full.object_vertices[0])
    assert part.sampled.sum() == len(floor_rows) < full.sampled.sum()
    np.testing.assert_array_equal(np.flatnonzero(part.sampled), floor_rows)
    np.testing.assert_array_equal(part.counts[floor_rows], full.counts[floor_rows])
    assert (part.counts[floor_rows] < part.unoccluded[floor_rows]).any()  # occ shadows
    with pytest.raises(ValueError, match=r"receivers names no object of the scene: \['wall'\]"):
        sample(scn, receivers=["floor", "wall"])


def test_sample_options_are_one_frozen_validated_record():
    """The keywords build a SampleOptions; passing one gives the same bits; it is frozen and
    a bad setting fails when it is made, before any stage runs."""
    import dataclasses

    from softocc.sampling import SampleOptions

    scn = small_scene(with_camera=False)
    opts = SampleOptions(method="lq5", resolution=10, estimator="weighted_ratio",
                         receivers=["floor"])
    assert opts.receivers == ("floor",) and opts.weighted
    a = sample(scn, method="lq5", resolution=10, estimator="weighted_ratio",
               receivers=["floor"])
    b = sample(scn, options=opts)
    for k in ("counts", "unoccluded", "irradiance", "visibility", "weighted"):
        assert getattr(a, k).tobytes() == getattr(b, k).tobytes(), k
    with pytest.raises(dataclasses.FrozenInstanceError):
        opts.method = "hq"  # type: ignore[misc]
    with pytest.raises(ValueError, match="resolution"):
        SampleOptions(resolution=0)
    with pytest.raises(ValueError, match="c_deg"):
        SampleOptions(c_deg=90.0)
    with pytest.raises(ValueError, match="perspective mode needs a camera"):
        SampleOptions(mode="perspective").for_scene(scn)


def test_stats_keys_are_the_same_for_every_method_and_resolution():
    """"5-7 per vertex" has one set of keys whatever the method, estimator or resolution
    (auto included); what does not apply is 0, {} or None."""
    scn = small_scene(with_camera=False)
    runs = [sample(scn, method=m, resolution=r, estimator=e)
            for m in ("hq", "lq", "lq5") for r in (8, "auto") for e in ("ratio", "weighted_ratio")]
    keys = STAGE_KEYS["5-7 per vertex"]
    for r in runs:
        s = r.stats["5-7 per vertex"]
        assert set(s) == keys, (r.method, r.resolution)
        assert sum(s["jobs per resolution"].values()) + s["queries known without drawing"] \
            // 2 >= s["jobs"] > 0
        assert (s["auto"] is None) == (r.resolution != "auto")
        assert s["distributed"] is None and s["reused"] == 0
        assert 0 <= s["query seconds"] <= s["seconds"]
        assert s["setup seconds"] + s["query seconds"] + s["result seconds"] <= s["seconds"]
