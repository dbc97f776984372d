"""Small programmatic scenes and lookups shared by the algorithm tests (stages, sample,
shade, cli).  Scenes are z-up; lights are quads facing down unless a test says otherwise."""

from __future__ import annotations

import numpy as np

from softocc.geometry import camera_matrix
from softocc.scene.model import Camera, Light, Material, Object, Scene
from softocc.scene.primitives import build

DOWN = (0.0, 0.0, -1.0)
UP = (0.0, 0.0, 1.0)


def plane(name: str, size=(2.0, 2.0), center=(0.0, 0.0, 0.0), normal=UP, subdivisions=1,
          color=(0.8, 0.8, 0.8), tangent=None) -> Object:
    """A flat grid object (``subdivisions`` an int or [nx, ny])."""
    g = build("plane", size=list(size), center=list(center), normal=list(normal),
              subdivisions=subdivisions, tangent=None if tangent is None else list(tangent))
    return g.to_object(name, Material(color=color))


def box(name: str, extents=(1.0, 1.0, 1.0), center=(0.0, 0.0, 0.0),
        color=(0.8, 0.8, 0.8)) -> Object:
    """An axis-aligned box object: 24 vertices (4 per face), 12 triangles."""
    g = build("box", extents=list(extents), center=list(center))
    return g.to_object(name, Material(color=color))


def quad_light(name: str, size=(1.0, 1.0), center=(0.0, 0.0, 4.0), normal=DOWN,
               **kw: object) -> Light:
    """A quad light (two triangles) facing along ``normal``; ``kw`` go to ``Light``."""
    g = build("quad", size=list(size), center=list(center), normal=list(normal))
    return Light(name, g.positions, g.triangles, **kw)


def omni_light(name: str, extents=(0.2, 0.2, 0.2), center=(0.0, 0.0, 4.0),
               **kw: object) -> Light:
    """A closed box light (kind omni)."""
    g = build("box", extents=list(extents), center=list(center))
    return Light(name, g.positions, g.triangles, kind="omni", **kw)


def sphere(name: str, radius=1.0, center=(0.0, 0.0, 0.0), subdivisions=2) -> Object:
    """An icosphere object (radial normals)."""
    g = build("sphere", radius=radius, subdivisions=subdivisions, center=list(center))
    return g.to_object(name)


def plate_on_block(s: float = 1.0) -> Scene:
    """A convex receiver: a 2 x 2 x 0.2 plate (top at z = 1.2 s) on a narrower 1 x 1 x 1
    block, beside a 3 x 1 light (z from 1.05 s to 2.05 s, facing -x) that straddles the
    plate's top plane and its y = +-s side planes; the block lies behind the plane of
    every plate vertex the light reaches, so nothing can shadow the plate.  ``s``: scale."""
    return scene([box("plate", (2 * s, 2 * s, 0.2 * s), center=(0, 0, 1.1 * s)),
                  box("block", (s, s, s), center=(0, 0, 0.5 * s))],
                 [quad_light("light", (3 * s, s), center=(1.6 * s, 0, 1.55 * s),
                             normal=(-1, 0, 0))])


def sphere_beside_light(s: float = 1.0) -> Scene:
    """A convex receiver: a unit sphere (times ``s``) and a 2 x 2 light at x = 2.5 s facing
    it, which straddles the tangent plane of every vertex on the sphere's top and bottom."""
    return scene([sphere("sphere", s)],
                 [quad_light("light", (2 * s, 2 * s), center=(2.5 * s, 0, 0),
                             normal=(-1, 0, 0))])


def blocked_beside_straddling() -> Scene:
    """A 6 x 6 floor (13 x 13 vertices) under a 1.5 x 1.5 light at height 3 centred on
    (-1, 0), a 2 x 2 slab at height 1.5 over x in [-2, 0] that hides it wholly from the
    floor vertex (-1, 0, 0), and a 2 x 2 light beside the floor (x = 4.5, facing -x) that
    straddles the floor's plane: its upper half lights every floor vertex from within
    ~14 degrees of the horizon, the rim of lq's 170-degree view."""
    return scene([plane("floor", (6, 6), subdivisions=12),
                  box("slab", (2.0, 2.0, 0.1), center=(-1.0, 0, 1.5))],
                 [quad_light("over", (1.5, 1.5), center=(-1.0, 0, 3.0)),
                  quad_light("side", (2, 2), center=(4.5, 0, 0.0), normal=(-1, 0, 0))])


def camera(eye, target, up=UP, fov_y=45.0, near=0.05, far=100.0, size=(64, 48)) -> Camera:
    return Camera(eye=eye, target=target, up=up, fov_y=fov_y, near=near, far=far, size=size)


def scene(objects, lights, cam: Camera | None = None) -> Scene:
    return Scene(tuple(objects), tuple(lights), cam)


def row(result, point, normal=UP) -> int:
    """The result row of the receiver vertex at ``point`` with ``normal`` (exact match)."""
    hit = np.flatnonzero((np.abs(result.positions - np.asarray(point)) < 1e-9).all(axis=1)
                         & (np.abs(result.normals - np.asarray(normal)) < 1e-9).all(axis=1))
    assert len(hit) == 1, f"no unique result row at {point} / {normal}: {hit}"
    return int(hit[0])


def rows_of(result, scn: Scene, name: str) -> np.ndarray:
    """The result rows of object ``name``'s vertices (unique, sorted)."""
    k = [o.name for o in scn.objects].index(name)
    return np.unique(result.object_vertices[k])


def pixel(cam: Camera, point) -> tuple[int, int]:
    """(row from the top, column) of the pixel whose area contains world ``point``."""
    c = camera_matrix(cam) @ np.append(np.asarray(point, dtype=np.float64), 1.0)
    assert c[3] > 0, "point behind the camera"
    w, h = cam.size
    x = (c[0] / c[3] + 1) / 2 * w
    y = (c[1] / c[3] + 1) / 2 * h
    assert 0 <= x < w and 0 <= y < h, f"point {point} is off screen ({x}, {y})"
    return h - 1 - int(y), int(x)


def on_screen(cam: Camera, points) -> np.ndarray:
    """(N,) bool: which world ``points`` (N, 3) project inside the camera's view volume."""
    p = np.asarray(points, dtype=np.float64)
    c = np.concatenate([p, np.ones((len(p), 1))], axis=1) @ camera_matrix(cam).T
    x, y, z, w = c.T
    return (w > 0) & (np.abs(x) <= w) & (np.abs(y) <= w) & (np.abs(z) <= w)
