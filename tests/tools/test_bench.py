"""tools/bench.py: the Pareto front, and a quick run on a tiny scene writes its outputs."""

import csv
import importlib.util
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("bench", ROOT / "tools" / "bench.py")
bench = importlib.util.module_from_spec(spec)
spec.loader.exec_module(bench)

TINY = """
[[object]]
name = "floor"
primitive = "plane"
size = [4, 4]
subdivisions = 4

[[object]]
name = "block"
primitive = "box"
extents = [1, 1, 0.5]
translate = [0.5, 0.0, 1.0]

[[light]]
primitive = "quad"
size = [1, 1]
center = [0, 0, 3]
normal = [0, 0, -1]
intensity = 5.0
"""


def test_pareto_front():
    t = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    e = np.array([5.0, 6.0, 2.0, 2.5, 1.0])
    assert bench.pareto(t, e).tolist() == [0, 2, 4]


def test_quick_run_writes_csv_table_and_chart(tmp_path):
    scene = tmp_path / "tiny.toml"
    scene.write_text(TINY)
    bench.main(["--scene", str(scene), "--out", str(tmp_path / "out"), "--quick"])
    rows = list(csv.DictReader(open(tmp_path / "out" / "bench.csv")))
    names = [r["method"] for r in rows]
    assert names[:2] == ["softocc hq R=8", "softocc hq R=32"] and "embree rays N=256" in names
    for r in rows:
        assert float(r["us_per_vertex"]) > 0
        assert 0 <= float(r["visibility_error"]) <= 1
    # More rays, less error (the reference is independent of them).
    rays = {r["method"]: float(r["irradiance_error"]) for r in rows if "embree" in r["method"]}
    assert rays["embree rays N=256"] < rays["embree rays N=16"]
    assert (tmp_path / "out" / "bench.png").stat().st_size > 10_000
    assert "| method |" in (tmp_path / "out" / "bench.md").read_text()
