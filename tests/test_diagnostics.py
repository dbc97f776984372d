"""Warnings for results that would be silently wrong: lq's lights too small for its view
(and the resolution it needs, picked by resolution="auto"), a light no query saw, a light
facing away, an all-zero result, a camera inside a closed object."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from softocc import diagnostics, shade
from softocc.sampling import sample
from softocc.scene.model import Object
from tests.stages import box, camera, plane, quad_light, scene

FLOOR = plane("floor", (4, 4), subdivisions=4)
LAMP = quad_light("lamp", (1, 1), center=(0, 0, 4), intensity=10.0)


def _sample(scn, **kw) -> tuple:
    """sample() and the texts of the warnings it gave."""
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        r = sample(scn, **kw)
    return r, [str(x.message) for x in w]


def test_lq_footprint_estimates_the_counted_pixels():
    """The estimate of lq_footprint against the light pixels lq's queries counted, on
    every lit floor vertex at R = 1024 (no occluder: the unoccluded counts): the light,
    about 11 pixels wide there, within the quantisation of its edges (-4 % ... +17 %)."""
    r, _ = _sample(scene([FLOOR], [LAMP]), method="lq", resolution=1024)
    rec = r.positions  # lq's eyes sit a hair above them: the same view of the light
    from softocc.geometry import look_at, perspective

    half_tan = np.tan(np.radians(170.0) / 2)
    mvps = perspective(np.full(len(rec), half_tan), 0.01, 100.0) @ look_at(rec, r.normals)
    omega = r.unshadowed[:, :, 0] / LAMP.intensity
    pixels, in_view = diagnostics.lq_footprint(mvps, rec, r.normals, LAMP.center[None],
                                               omega, half_tan)
    assert in_view.all()
    ratio = r.unoccluded[:, 0] / (pixels[:, 0] * 1024 ** 2)
    assert 0.9 < ratio.min() and ratio.max() < 1.25, ratio


def test_lq_too_small_warns_with_the_resolution_that_resolves_it():
    scn = scene([FLOOR], [LAMP])
    r, msgs = _sample(scn, method="lq", resolution=32)
    (msg,) = msgs
    assert msg.startswith("method 'lq': of 25 lit vertex-light pairs, 25 cover under 4 "
                          "pixels at R = 32 (R = ")
    assert "they carry 100% of the unshadowed irradiance" in msg and "method='hq'" in msg
    # True: most floor vertices counted under 4 light pixels, some none at all.
    assert (r.unoccluded[:, 0] < 4).mean() > 0.5 and (r.unoccluded[:, 0] == 0).any()
    need = int(msg.split("(R = ")[1].split(" ")[0])
    assert 64 < need < 512
    r, msgs = _sample(scn, method="lq", resolution=need)
    assert msgs == []
    assert (r.unoccluded[:, 0] >= 3).all()  # every vertex now counts the light


def test_lq_auto_resolution_resolves_the_lights():
    scn = scene([FLOOR, plane("occ", (0.6, 0.6), center=(0, 0, 2))], [LAMP])
    r, msgs = _sample(scn, method="lq", resolution="auto", tolerance=0.01)
    assert msgs == []
    drawn = r.pair_resolution[:, 0] > 0
    assert drawn.any() and (r.pair_resolution[drawn, 0] >= 128).all()
    assert (r.unoccluded[drawn, 0] >= 3).all()


def test_lq_light_outside_its_view_warns_that_no_resolution_helps():
    """C = 30: lq's view is 150 degrees wide; a light 84 degrees off the normal lies
    outside it and is never counted."""
    d = np.array([np.sin(np.radians(84)), 0.0, np.cos(np.radians(84))])
    light = quad_light("low", (0.25, 0.25), center=tuple(2 * d), normal=tuple(-d))
    probe = plane("probe", (0.05, 0.05))
    r, msgs = _sample(scene([probe], [light]), method="lq", resolution=256, c_deg=30.0)
    assert not r.irradiance.any() and r.unshadowed.any()
    assert any("4 have the light's centre outside lq's 150-degree view (no resolution "
               "helps)" in m for m in msgs), msgs
    assert any(m.startswith("the result is all zero: none of the 4 lit") for m in msgs)


def test_a_light_no_query_saw_warns():
    """A 1 x 0.0001 strip light: hq's frustum is fitted to its box, but at R = 8 the
    strip lies between two rows of pixel centres, so no query counts a pixel of it and
    the ratio estimator reads 0 for every vertex: loudly now."""
    strip = quad_light("strip", (1, 1e-4), center=(0, 0, 4), intensity=10.0)
    r, msgs = _sample(scene([FLOOR], [strip]), resolution=8)
    assert not r.irradiance.any() and (r.unshadowed > 0).all()
    assert any(m.startswith("light 'strip': 25 of 25 lit vertex-light pairs (100% of its "
                            "unshadowed irradiance) counted no light pixel at R = 8")
               for m in msgs), msgs
    _, msgs = _sample(scene([FLOOR], [LAMP]), resolution=8)
    assert msgs == []


def test_a_light_facing_away_and_a_light_lighting_nothing_warn():
    away = quad_light("away", (1, 1), center=(0, 0, 4), normal=(0, 0, 1))
    r, msgs = _sample(scene([FLOOR], [away]), resolution=8)
    assert msgs == ["light 'away' faces away from everything: every object vertex lies "
                    "behind its emitting plane, so it lights nothing (check its normal, or "
                    "make it two-sided)",
                    "the result is all zero: no vertex was sampled (stage 3: no object "
                    "lies in a light's frustum)"]
    # A narrow spot far to the side: the floor lies in front of it, outside its cone.
    spot = quad_light("spot", (0.2, 0.2), center=(10, 0, 4), kind="spot", angle=20.0)
    r, msgs = _sample(scene([FLOOR], [LAMP, spot]), resolution=8)
    assert msgs == ["light 'spot' lights no sampled vertex: those in front of it face away "
                    "from it or lie outside its angle of influence"]
    assert r.irradiance[:, 0].any() and not r.irradiance[:, 1].any()


def test_all_zero_in_shadow_says_so():
    roof = plane("roof", (8, 8), center=(0, 0, 2))
    r, msgs = _sample(scene([FLOOR, roof], [LAMP]), resolution=8, receivers=["floor"])
    assert msgs == ["the result is all zero: none of the 25 lit vertex-light pairs counted "
                    "a visible light pixel (everything is in shadow, or the lights cover no "
                    "pixel)"]


def test_winding_number():
    b = box("b", (2, 2, 2))
    tri = np.asarray(b.triangles)
    assert diagnostics.winding_number(np.zeros(3), b.positions, tri) == pytest.approx(1.0)
    assert diagnostics.winding_number(np.array([0.9, -0.5, 0.3]), b.positions, tri) == \
        pytest.approx(1.0)
    assert diagnostics.winding_number(np.array([1.5, 0, 0]), b.positions, tri) == \
        pytest.approx(0.0, abs=1e-12)
    assert diagnostics.winding_number(np.zeros(3), b.positions, tri[:, ::-1]) == \
        pytest.approx(-1.0)


def test_camera_inside_a_closed_object_warns_in_sample_and_render():
    cam = camera((0, 0, 0.5), (1, 1, 0), size=(16, 12))
    b = box("b", (2, 2, 2))
    r, msgs = _sample(scene([FLOOR, b], [LAMP], cam), resolution=8)
    inside = ("the camera's eye [0.0, 0.0, 0.5] lies inside the closed object 'b': the view "
              "sees its inside faces (move the camera, or sample in global mode)")
    assert inside in msgs
    with pytest.warns(UserWarning, match="lies inside the closed object 'b'"):
        shade.render(scene([FLOOR, b], [LAMP], cam), r)
    # A room (wound inwards) around the eye, an open object, an object beside it: quiet.
    room = Object("room", b.positions, np.asarray(b.triangles)[:, ::-1])
    open_box = Object("open", b.positions, np.asarray(b.triangles)[2:])
    beside = box("beside", (1, 1, 1), center=(3, 3, 0.5))
    for other in (room, open_box, beside):
        _, msgs = _sample(scene([FLOOR, other], [LAMP], cam), resolution=8)
        assert not any("inside" in m for m in msgs), (other.name, msgs)
