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

from softocc.sampling import SampleResult, sample
from tests.stages import box, camera, plane, quad_light, scene

ROOT = Path(__file__).resolve().parents[1]

STAGE_KEYS = {
    "1 view frustum": {"objects in", "objects out", "lights in", "lights out", "seconds"},
    "2 view occlusion": {"objects in", "objects out", "queries", "seconds"},
    "3 light frustum": {"objects in", "objects out", "occluders", "seconds"},
    "4 back faces": {"faces in", "faces out", "vertices out", "skipped", "seconds"},
    "5-7 per vertex": {"vertices in", "vertex-light pairs lit", "vertex-light pairs unlit",
                       "jobs", "queries", "estimator",
                       "queries known without drawing", "occluder_draws", "hq fallbacks",
                       "fragments", "occluders", "c_deg",
                       "resolution", "backend", "seconds"},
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
            assert r.stats[stage]["seconds"] >= 0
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
                                    "resolution"}
            for key in arrays:
                np.testing.assert_array_equal(z[key], getattr(r, key))
                assert z[key].dtype == getattr(r, key).dtype
            assert z["light_names"].tolist() == r.light_names
            assert (str(z["method"]), str(z["estimator"]), str(z["resolution"])) == \
                (method, "ratio", "12")
    w = sample(small_scene(with_camera=False), resolution=8, estimator="weighted_ratio")
    with np.load(w.save_npz(tmp_path / "w.npz")) as z:
        np.testing.assert_array_equal(z["weighted"], w.weighted)
        np.testing.assert_array_equal(z["weighted_unoccluded"], w.weighted_unoccluded)
        assert str(z["estimator"]) == "weighted_ratio"
    assert isinstance(res["hq"], SampleResult)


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
    except Exception:  # noqa: BLE001 - any failure to open a GL context means "not here"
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
