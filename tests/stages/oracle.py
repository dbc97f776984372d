"""The stored oracle of ``softocc.sample``: sha256 digests of every result array for every
scene in ``scenes/`` under a set of settings (``CASES``), recorded from the implementation
before stages 5-7 were compiled (``tests/data/sample_digests.json``), so any rewrite must
reproduce its bits.

``python -m tests.stages.oracle --write`` records them again (only when a change of the
results is intended and understood); ``tests/stages/test_oracle.py`` compares.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data" / "sample_digests.json"
SCENES = sorted(p.name for p in (ROOT / "scenes").iterdir()
                if p.suffix in (".toml", ".3ds"))

# (label, sample() keywords).  Modest resolutions: the oracle is about bits, not accuracy.
SETTINGS = {
    "hq16": {"method": "hq", "resolution": 16},
    "hq16-wr": {"method": "hq", "resolution": 16, "estimator": "weighted_ratio"},
    "hq12-w": {"method": "hq", "resolution": 12, "estimator": "weighted"},
    "lq5-16": {"method": "lq5", "resolution": 16},
    "lq5-16-wr": {"method": "lq5", "resolution": 16, "estimator": "weighted_ratio"},
    "lq48": {"method": "lq", "resolution": 48},
    "auto-hq": {"method": "hq", "resolution": "auto", "tolerance": 1e-2},
    "auto-lq5-wr": {"method": "lq5", "resolution": "auto", "tolerance": 1e-2,
                    "estimator": "weighted_ratio"},
    "hq16-global": {"method": "hq", "resolution": 16, "mode": "global"},
    "hq16-recv": {"method": "hq", "resolution": 16, "occluders": "receivers"},
}
# The 103k-vertex terrain: the hq settings only (lq and lq5 there add minutes, no branch).
LARGE = ("hq16", "hq16-wr", "auto-hq")

RESULT_ARRAYS = ("positions", "normals", "sampled", "counts", "unoccluded", "visibility",
                 "irradiance", "unshadowed", "pair_resolution", "known", "weighted",
                 "weighted_unoccluded", "culled_by")


def cases() -> list[tuple[str, str]]:
    """Every (scene file name, setting label) the oracle holds."""
    return [(s, k) for s in SCENES for k in SETTINGS if s != "large.toml" or k in LARGE]


def digest(a: np.ndarray | None) -> str | None:
    """sha256 of an array's dtype, shape and bytes, its first 20 hex digits (80 bits: the
    file stays small, a chance match stays out of reach); None for a missing array."""
    if a is None:
        return None
    a = np.ascontiguousarray(a)
    return hashlib.sha256(str((a.dtype.str, a.shape)).encode() + a.tobytes()).hexdigest()[:20]


def result_digests(result) -> dict[str, str | None]:  # noqa: ANN001 - SampleResult
    """Per result array its ``digest``, and the per-object row maps in one."""
    out = {k: digest(getattr(result, k)) for k in RESULT_ARRAYS}
    rows = result.object_vertices
    out["object_vertices"] = digest(np.concatenate(rows) if rows else np.zeros(0, np.int64))
    return out


def run_case(scene_name: str, label: str) -> dict[str, str | None]:
    """``result_digests`` of ``sample`` on ``scenes/<scene_name>`` with setting ``label``."""
    import warnings

    import softocc
    from softocc import scene as scene_mod

    scene = scene_mod.load(ROOT / "scenes" / scene_name)
    kw = dict(SETTINGS[label])
    if kw.get("mode") == "global" and scene.mode == "global":
        kw.pop("mode")  # a global scene's default
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # diagnostics are not the oracle's business
        result = softocc.sample(scene, **kw)
    return result_digests(result)


def main(argv: list[str]) -> int:
    if argv != ["--write"]:
        print("usage: python -m tests.stages.oracle --write", file=sys.stderr)
        return 2
    out = {f"{s}:{k}": run_case(s, k) for s, k in cases()}
    DATA.write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")
    print(f"wrote {len(out)} cases to {DATA}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
