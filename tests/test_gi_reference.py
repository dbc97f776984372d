"""Global illumination against an independent path tracer: Mitsuba 3's, stored.

``docs/gi_reference_cornell.npz`` holds Mitsuba's direct and indirect irradiance at every
vertex of the Cornell box (tools/gi_reference.py: its own BVH, light sampling and path
integrator), so this comparison needs no Mitsuba; the Lambert check of its light model
runs where Mitsuba is installed."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from softocc import load_scene
from softocc.radiosity import global_illumination

ROOT = Path(__file__).resolve().parents[1]
REF = ROOT / "docs" / "gi_reference_cornell.npz"


def matched_rows(gi, ref) -> np.ndarray:
    key = {tuple(np.round(np.r_[p, n], 9)): i
           for i, (p, n) in enumerate(zip(gi.positions, gi.normals, strict=True))}
    return np.array([key[tuple(np.round(np.r_[p, n], 9))]
                     for p, n in zip(ref["positions"], ref["normals"], strict=True)])


def nmae(a, b) -> float:
    return float(np.abs(a - b).mean() / np.abs(b).mean())


def test_cornell_box_against_mitsuba():
    ref = np.load(REF)
    scn = load_scene(ROOT / "scenes" / "cornell.toml")
    gi = global_illumination(scn, resolution=32, bounces=int(ref["bounces"]))
    rows = matched_rows(gi, ref)
    assert len(rows) == len(gi.positions)  # every vertex, the lights' included
    total = ref["direct"] + ref["indirect"]
    assert nmae(gi.direct[rows], ref["direct"]) < 2e-3
    # The reference's own noise is far below the error measured.
    assert ref["stderr"].mean() / np.abs(total).mean() < 4e-3
    err = nmae(gi.total[rows], total)
    # measured 7.7e-3 (2.4e-2 on the scene's own triangles as patches: the hidden
    # elements and sub-patches, docs/gi.md)
    assert err < 1e-2, err
    # every surface, the ceiling (no direct light at all) included: measured 5e-3 ...
    # 1.5e-2 on the walls, 2.8e-2 and 3.8e-2 at the boxes' 24 corner vertices each
    for k, o in enumerate(scn.objects):
        r = np.flatnonzero(np.isin(rows, gi.result.object_vertices[k]))
        assert nmae(gi.total[rows[r]], total[r]) < (0.05 if "box" in o.name else 0.02), o.name


@pytest.mark.parametrize("bounces", [1, 8])
def test_cornell_box_against_mitsuba_at_1_and_8_bounces(bounces):
    # The convergence check: references made at 1 and 8 bounces
    # (docs/gi_reference_cornell_b{1,8}.npz, 16,384 paths a vertex).
    path = ROOT / "docs" / f"gi_reference_cornell_b{bounces}.npz"
    assert path.exists(), f"{path.name} missing (tools/gi_reference.py --bounces {bounces})"
    ref = np.load(path)
    assert int(ref["bounces"]) == bounces
    scn = load_scene(ROOT / "scenes" / "cornell.toml")
    gi = global_illumination(scn, resolution=32, bounces=bounces)
    rows = matched_rows(gi, ref)
    total = ref["direct"] + ref["indirect"]
    assert ref["stderr"].mean() / np.abs(total).mean() < 5e-3
    assert nmae(gi.total[rows], total) < {1: 9e-3, 8: 1.1e-2}[bounces]  # measured: docs/gi.md


def test_room_against_mitsuba():
    # The second scene: a room lit through a window, most of its light bounced
    # (docs/gi_reference_room.npz, 8,192 paths a vertex, its noise 4.9e-3).
    ref = np.load(ROOT / "docs" / "gi_reference_room.npz")
    scn = load_scene(ROOT / "scenes" / "room.toml")
    gi = global_illumination(scn, resolution=32, bounces=int(ref["bounces"]))
    rows = matched_rows(gi, ref)
    total = ref["direct"] + ref["indirect"]
    assert nmae(gi.direct[rows], ref["direct"]) < 3e-3  # measured 1.3e-3
    assert nmae(gi.total[rows], total) < 0.025  # measured 1.9e-2 (3.9e-2 on its own patches)


@pytest.mark.slow
def test_cornell_box_refined_meets_the_target():
    # Patches are triangles lit by the mean of their vertices: the boxes' faces (two
    # triangles each) reflect the mean of their corners.  Split so that no edge exceeds
    # 0.1, the error at the original vertices falls below 1e-2 (measured 7.0e-3).
    ref = np.load(REF)
    scn = load_scene(ROOT / "scenes" / "cornell.toml")
    gi = global_illumination(scn, resolution=32, bounces=int(ref["bounces"]), max_edge=0.1,
                             elements=None, emitter_split=None)
    assert len(gi.positions) > 4 * len(ref["positions"])
    rows = matched_rows(gi, ref)  # the original vertices are vertices of the refined mesh
    assert nmae(gi.total[rows], ref["direct"] + ref["indirect"]) < 1e-2


@pytest.mark.slow
def test_mitsuba_light_model_is_lamberts():
    if importlib.util.find_spec("mitsuba") is None:
        pytest.skip("mitsuba is not installed (pip install mitsuba==3.8.0 drjit==1.3.1)")
    spec = importlib.util.spec_from_file_location("gi_reference",
                                                  ROOT / "tools" / "gi_reference.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    got, want = mod.lambert_check(1 << 20)
    assert abs(got / want - 1) < 3e-3
