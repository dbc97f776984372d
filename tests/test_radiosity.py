"""The radiosity version: hemicube form factors and gathered interreflection."""

import dataclasses

import numpy as np
import pytest

from softocc.radiosity import form_factors, gather, hemicube_frusta, hemicube_weights
from softocc.sampling import sample

from .stages import plane, quad_light, scene


def closed_room(albedo=0.8):
    up, down = (0, 0, 1), (0, 0, -1)
    walls = [
        plane("floor", (4, 4), center=(0, 0, 0), normal=up, subdivisions=4),
        plane("ceiling", (4, 4), center=(0, 0, 4), normal=down, subdivisions=2),
        plane("w1", (4, 4), center=(2, 0, 2), normal=(-1, 0, 0), subdivisions=2),
        plane("w2", (4, 4), center=(-2, 0, 2), normal=(1, 0, 0), subdivisions=2),
        plane("w3", (4, 4), center=(0, 2, 2), normal=(0, -1, 0), subdivisions=2),
        plane("w4", (4, 4), center=(0, -2, 2), normal=(0, 1, 0), subdivisions=2),
    ]
    for w in walls:
        object.__setattr__(w.material, "color", np.full(3, albedo))
    return scene(walls, [quad_light("light", size=(1, 1), center=(0, 0, 3.9))])


def planes_through(r) -> np.ndarray:
    """How many of the 4 x 4 x 4 room's six wall planes pass through each result row: 1
    inside a wall, 2 on an edge of the room, 3 in a corner."""
    p = r.positions
    on = np.isclose(np.abs(p[:, 0]), 2) * 1 + np.isclose(np.abs(p[:, 1]), 2)
    return on + (np.isclose(p[:, 2], 0) | np.isclose(p[:, 2], 4))


def interior(r) -> np.ndarray:
    """Sampled rows not on an edge or corner of the room."""
    return np.flatnonzero(r.sampled & (planes_through(r) == 1))


@pytest.mark.parametrize("normal", [(0, 0, 1), (0.6, 0, 0.8), (-0.3, 0.5, -0.8)])
def test_hemicube_weights_sum_to_one(normal):
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    w = hemicube_weights(hemicube_frusta(np.zeros(3), n, 0.01, 10.0, 0.0), n, 64)
    assert abs(w.astype(np.float64).sum() - 1.0) < 2e-3  # the hemisphere, up to pixels
    # Cohen & Greenberg's closed forms on the top face and a side face (rows bottom-up).
    c = (np.arange(64) + 0.5) / 64 * 2 - 1
    X, Y = np.meshgrid(c, c)
    dA = (2.0 / 64) ** 2
    np.testing.assert_allclose(w[0], dA / (np.pi * (X * X + Y * Y + 1) ** 2), rtol=1e-5)
    side = np.where(Y > 0, Y * dA / (np.pi * (X * X + Y * Y + 1) ** 2), 0.0)
    np.testing.assert_allclose(w[1], side, rtol=1e-5, atol=1e-12)


def test_form_factors_of_a_closed_room_sum_to_one():
    scn = closed_room()
    r = sample(scn, resolution=8)
    F = form_factors(scn, r, resolution=32)
    rows = interior(r)
    # A vertex inside a closed room sees a surface in every direction...
    sums = F[rows].sum(axis=1)
    assert np.abs(sums - 1.0).max() < 0.02, sums.min()
    # ... and one on an edge of the room half of it (the rest lies beyond the wall plane
    # through it), one in a corner a quarter.
    edge = np.flatnonzero(r.sampled & (planes_through(r) == 2))
    corner = np.flatnonzero(r.sampled & (planes_through(r) == 3))
    assert len(edge) and len(corner)
    assert np.abs(F[edge].sum(axis=1) - 0.5).max() < 0.02
    assert np.abs(F[corner].sum(axis=1) - 0.25).max() < 0.02
    assert (F >= 0).all() and not F[~r.sampled].any()


def test_gather_adds_interreflection_and_converges():
    scn = closed_room(albedo=0.5)
    r = sample(scn, resolution=8)
    direct = r.irradiance.sum(axis=1)
    e0 = gather(scn, r, resolution=16, bounces=0)
    assert np.array_equal(e0, direct)
    e1 = gather(scn, r, resolution=16, bounces=1)
    e4 = gather(scn, r, resolution=16, bounces=4)
    rows = interior(r)
    assert (e1[rows] > direct[rows]).all() and (e4[rows] >= e1[rows] - 1e-12).all()
    assert (e4[rows] - e1[rows]).max() < (e1[rows] - direct[rows]).max()  # bounces shrink
    with pytest.raises(ValueError, match="bounces"):
        gather(scn, r, bounces=-1)


def test_one_bounce_of_uniform_light_in_a_closed_room():
    # Uniform direct irradiance E0 on every surface of albedo rho: one bounce brings each
    # interior vertex (which sees surfaces all round, sum F = 1) exactly E0 (1 + rho).
    rho = 0.6
    scn = closed_room(albedo=rho)
    r = sample(scn, resolution=8)
    uniform = dataclasses.replace(r, irradiance=np.ones_like(r.irradiance[:, :1]))
    e1 = gather(scn, uniform, resolution=32, bounces=1)
    rows = interior(r)
    assert np.abs(e1[rows] - (1 + rho)).max() < 0.02 * (1 + rho)


def test_cli_bounces(tmp_path, capsys):
    from pathlib import Path

    from softocc.cli import main

    scene_file = Path(__file__).resolve().parents[1] / "scenes" / "cornell.toml"
    out = tmp_path / "gi.png"
    assert main(["render", str(scene_file), "--resolution", "8", "--bounces", "1",
                 "--quiet", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    before, after = (float(x) for x in text.split("mean irradiance ")[1].split(",")[0]
                     .split(" -> "))
    assert after > before > 0 and out.stat().st_size > 1000
    assert main(["render", str(scene_file), "--bounces", "-2", "--quiet"]) == 2
