"""The staged algorithm and the shaded image through the moderngl adapter equal the
software backend's, on a shipped scene."""

from pathlib import Path

import numpy as np

import softocc
from softocc.sampling import sample
from softocc.shade import lit_map, render

from .gl_support import require_gl

SCENES = Path(__file__).resolve().parents[2] / "scenes"


def test_cornell_counts_and_image_identical_on_both_backends() -> None:
    require_gl()
    scene = softocc.load_scene(SCENES / "cornell.toml")
    soft = sample(scene, method="hq", resolution=16, backend="soft")
    gl = sample(scene, method="hq", resolution=16, backend="moderngl")
    assert soft.stats["5-7 per vertex"]["jobs"] > 1000
    assert np.array_equal(soft.counts, gl.counts)
    assert np.array_equal(soft.unoccluded, gl.unoccluded)
    assert [s["objects out"] for k, s in soft.stats.items() if k.startswith(("1", "2", "3"))] \
        == [s["objects out"] for k, s in gl.stats.items() if k.startswith(("1", "2", "3"))]
    img_soft = render(scene, soft, backend="soft")
    img_gl = render(scene, gl, backend="moderngl")
    assert img_soft.shape == (512, 512, 3) and img_soft.max() > 200
    assert np.array_equal(img_soft, img_gl)
    assert np.array_equal(lit_map(scene, soft, "soft"), lit_map(scene, gl, "moderngl"))


def test_horizon_quads_count_alike_on_both_backends() -> None:
    """Convex receivers beside a light straddling their planes: the clip-space horizon
    quads (depth 0, clip z = -w) hide the same pixels on llvmpipe as in the software
    pipeline."""
    require_gl()
    from tests.stages import plate_on_block, sphere_beside_light

    for scene, receivers in ((plate_on_block(), ["plate"]), (sphere_beside_light(), None)):
        for method in ("hq", "lq5"):
            soft = sample(scene, method=method, resolution=32, receivers=receivers)
            gl = sample(scene, method=method, resolution=32, receivers=receivers,
                        backend="moderngl")
            assert (soft.unoccluded > 0).sum() > 10
            assert np.array_equal(soft.counts, gl.counts)
            assert np.array_equal(soft.unoccluded, gl.unoccluded)


def test_lq_weighted_visibility_alike_on_both_backends() -> None:
    """lq's result is its weighted queries' fraction (one weight image for every job):
    the same counts on llvmpipe, the weighted sums to float32 blending's rounding."""
    require_gl()
    from tests.stages import blocked_beside_straddling

    scene = blocked_beside_straddling()
    soft = sample(scene, method="lq", resolution=256, receivers=["floor"])
    gl = sample(scene, method="lq", resolution=256, receivers=["floor"], backend="moderngl")
    assert (soft.unoccluded > 0).sum() > 100
    assert np.array_equal(soft.counts, gl.counts)
    assert np.array_equal(soft.unoccluded, gl.unoccluded)
    np.testing.assert_allclose(gl.weighted, soft.weighted, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(gl.visibility, soft.visibility, rtol=1e-5, atol=1e-9)
