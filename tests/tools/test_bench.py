"""tools/bench.py: the Pareto front, and a quick run on a tiny scene writes its outputs."""

import csv
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import lamp_toml, load_tool, object_toml

ROOT = Path(__file__).resolve().parents[2]
bench = load_tool("bench")

TINY = (object_toml("floor", "plane", size=[4, 4], subdivisions=4)
        + object_toml("block", "box", extents=[1, 1, 0.5], translate=[0.5, 0.0, 1.0])
        + lamp_toml([0, 0, 3], 5.0, name=None))


def test_pareto_front():
    t = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    e = np.array([5.0, 6.0, 2.0, 2.5, 1.0])
    assert bench.pareto(t, e).tolist() == [0, 2, 4]


def test_time_at_interpolates_the_front_log_log():
    t = np.array([1.0, 10.0, 100.0, 5.0])
    e = np.array([1e-2, 1e-3, 1e-4, 5e-2])  # the last point is off the front
    assert np.isclose(bench.time_at(t, e, 1e-3), 10.0)
    assert np.isclose(bench.time_at(t, e, np.sqrt(1e-2 * 1e-3)), np.sqrt(10.0))
    assert bench.time_at(t, e, 2e-2) == 1.0
    assert bench.time_at(t, e, 1e-5) == np.inf


def test_fit_power_recovers_the_exponent():
    x = np.array([8.0, 16, 32, 64])
    k, p = bench.fit_power(x, 0.5 * x ** -1.3)
    assert np.isclose(k, 0.5) and np.isclose(p, 1.3)


@pytest.mark.slow
def test_quick_run_writes_csv_table_and_chart(tmp_path):
    scene = tmp_path / "tiny.toml"
    scene.write_text(TINY)
    bench.main(["--scene", str(scene), "--out", str(tmp_path / "out"), "--quick"])
    rows = list(csv.DictReader(open(tmp_path / "out" / "bench.csv")))
    names = [r["method"] for r in rows]
    assert names[:2] == ["softocc hq R=8 ratio", "softocc hq R=32 ratio"]
    assert "softocc hq auto tol=0.003 weighted_ratio" in names and "embree rays N=256" in names
    for r in rows:
        assert float(r["us_per_vertex"]) > 0
        assert 0 <= float(r["visibility_error"]) <= 1
    # More rays, less error (the reference is independent of them).
    rays = {r["method"]: float(r["irradiance_error"]) for r in rows if "embree" in r["method"]}
    assert rays["embree rays N=256"] < rays["embree rays N=16"]
    # The weighted estimator converges from R = 8 to 32.
    err = {r["method"]: float(r["irradiance_error"]) for r in rows}
    assert err["softocc hq R=32 weighted"] < err["softocc hq R=8 weighted"]
    assert (tmp_path / "out" / "bench.png").stat().st_size > 10_000
    md = (tmp_path / "out" / "bench.md").read_text()
    assert "| method |" in md and "fitted irradiance error" in md
    from tests.adapters.gl_support import gl_status, on_ci

    if gl_status()[0] is not None or on_ci():
        assert "adapter llvmpipe LP_NUM_THREADS=0 hq R=32" in names
        assert any(n.startswith("llvmpipe lean loop LP_NUM_THREADS=0") for n in names)
        assert "not run" not in md
        # Per thread setting: softocc vs the adapter, vs the lean loop, the adapter vs it.
        assert md.count("counts identical: yes") == 6


def test_ceil2_rounds_up_to_two_digits():
    for v in (0.0241, 0.013, 8.8e-4, 3.08e-5, 0.0999, 1e-3):
        s = bench.ceil2(v)
        assert float(s) >= v and float(s) <= v * 1.1 + 1e-300, (v, s)
    assert bench.ceil2(0.0241) == "2.5e-2" and bench.ceil2(0.0) == "0.0"


def test_auto_kappa_and_envelope():
    """Two pairs drawn, one penumbra (its pilot saw half the light), one clean; a free pair
    adds nothing; the envelope is the larger table, non-increasing in R."""
    levels = len(bench.AUTO_LEVELS)
    truth = np.array([[1.0], [0.5], [2.0]])
    un = np.array([[1.0], [1.0], [2.0]])
    known = np.array([[False], [False], [True]])
    pilot = (np.array([[4.0], [2.0], [0.0]]), np.array([[4.0], [4.0], [0.0]]),
             np.array([[100], [100], [0]]))
    fixed = {R: truth + np.array([[0.0], [0.1 / R], [1.0]]) for R in bench.AUTO_LEVELS}
    k = bench.auto_kappa(truth, un, known, pilot, fixed, np.ones(3, bool), "weighted_ratio")
    np.testing.assert_allclose(k["penumbra"], [0.1 / R for R in bench.AUTO_LEVELS])
    np.testing.assert_array_equal(k["clean"], np.zeros(levels))
    assert k["share"] == {"penumbra": 1.0 / 3.5, "clean": 1.0 / 3.5}
    other = {"penumbra": np.linspace(0.5, 0.1, levels)[::-1], "clean": np.full(levels, 1e-3)}
    env = bench.auto_envelope([k, other])
    np.testing.assert_allclose(env["penumbra"], np.full(levels, 0.5))
    np.testing.assert_allclose(env["clean"], np.full(levels, 1e-3))


def test_quick_auto_run_writes_the_calibration(tmp_path):
    scene = tmp_path / "tiny.toml"
    scene.write_text(TINY)
    bench.main(["--auto", "--quick", "--repeat", "1", "--scene", str(scene),
                "--out", str(tmp_path / "out")])
    md = (tmp_path / "out" / "auto.md").read_text()
    assert "AUTO_MODEL = {" in md and "| scene | estimator | tolerance |" in md
    rows = list(csv.DictReader(open(tmp_path / "out" / "auto.csv")))
    assert {r["kind"] for r in rows} == {"fixed", "auto"} and len(rows) == 3 * (7 + 3)
    assert (tmp_path / "out" / "auto.png").stat().st_size > 10_000
