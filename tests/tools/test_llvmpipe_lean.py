"""tools/llvmpipe_lean.py: the lean raw-GL loop replays softocc's hq jobs on llvmpipe and
gets softocc's counts (a differential check of the captured jobs, not only a timer)."""

from pathlib import Path

import numpy as np

from tests.adapters.gl_support import require_gl
from tests.helpers import lamp_toml, load_tool, object_toml

ROOT = Path(__file__).resolve().parents[2]
lean = load_tool("llvmpipe_lean")

SCENE = (object_toml("floor", "plane", size=[4, 4], subdivisions=6)
         + object_toml("block", "box", extents=[1, 1, 0.5], translate=[0.4, 0.2, 1.0])
         + lamp_toml([0, 0, 3], 5.0))


def test_lean_loop_counts_equal_softocc(tmp_path):
    require_gl()
    path = tmp_path / "s.toml"
    path.write_text(SCENE)
    calls, result = lean.capture_hq(str(path), 16)
    jobs = sum(len(c["mvps"]) for c in calls)
    assert jobs == result.stats["5-7 per vertex"]["jobs"]
    gl = lean.Lean(16)
    shadowed = 0
    for deferred in (False, True):
        queries = 0
        for call in calls:
            unocc, occl, nq = lean.run_lean(gl, call, deferred)
            queries += nq
            assert np.array_equal(unocc, call["unoccluded"])
            assert np.array_equal(occl, call["occluded"])
            shadowed += int((occl < unocc).sum())
        assert jobs < queries < 2 * jobs  # a second query only where an occluder is drawn
    assert shadowed > 0  # the block shadows part of the floor: the counts differ there
