"""Model files as scenes.

``load_model_scene(path)`` makes a whole ``Scene`` of one model file (read by
``loaders.load_mesh_file``), taking as lights the objects whose material emits (OBJ/MTL
``Ke``, glTF ``emissiveFactor``, 3DS self-illumination) or whose name matches
``light_pattern`` — never "the first object" — and giving a model without lights a
default one above it (``overhead_light``), on request a floor (``ground_plane``) and a
camera (``three_quarter_camera``); ``from_trimesh`` does the same for meshes in memory.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..geometry import is_closed, signed_volume
from .loaders import Y_UP, load_mesh_file, model_up, trimesh_objects
from .model import (
    Camera,
    Light,
    Material,
    Object,
    Scene,
    SceneError,
    unique_names,
)
from .primitives import build
from .tds import TdsCamera, camera_frame, lens_to_fov_x


def camera_from_tds(cam: TdsCamera, bounds: np.ndarray, size: tuple[int, int] = (640, 480),
                    path: Path | None = None, up: str = "z") -> Camera:
    """A world ``Camera`` from a .3ds camera (in the coordinates of a file whose up axis
    is ``up``; its roll is about the file's z, as 3D Studio's): the lens gives the
    horizontal field of view on 36 mm film, ``size`` the aspect; near / far from its
    ranges chunk when valid, else ``far`` = distance to the centre of ``bounds`` (world)
    + their diagonal, ``near`` = far / 1000."""
    w, h = size
    r = Y_UP[:3, :3] if up == "y" else np.eye(3)
    try:
        # Corrupt files can hold huge or coincident positions: compute quietly, then check.
        with np.errstate(all="ignore"):
            d = np.asarray(cam.target, np.float64) - np.asarray(cam.position, np.float64)
            if not (np.isfinite(d).all() and np.linalg.norm(d) > 0):
                raise SceneError("the camera's position and target coincide")
            fov_x = lens_to_fov_x(cam.lens)
            fov_y = math.degrees(2 * math.atan(math.tan(math.radians(fov_x) / 2) * h / w))
            roll_up = camera_frame(cam.position, cam.target, cam.roll)
            near, far = cam.near, cam.far
            if near is None or far is None or not 0 < near < far:
                diag = float(np.linalg.norm(bounds[1] - bounds[0]))
                far = float(np.linalg.norm(r @ cam.position - bounds.mean(axis=0))) + diag
                near = far / 1000.0
        return Camera(r @ cam.position, r @ cam.target, r @ roll_up, fov_y, near, far, (w, h))
    except SceneError as e:
        raise SceneError(e.detail, path=path, key=f"camera {cam.name!r}", chunk=0x4700,
                         offset=cam.offset) from None


def light_from_object(obj: Object, kind: str | None = None, intensity: float | None = None,
                      two_sided: bool = False, angle: float = 180.0) -> Light:
    """``obj``'s mesh as a ``Light``.  ``kind`` None: "omni" for a closed outward mesh,
    else "area"; ``angle``: the full cone of a spot light, degrees.  Intensity and
    color: from the material's emission (intensity = its largest channel, color =
    emission / intensity) unless ``intensity`` is given; a non-emissive object (picked
    by name) emits white at ``intensity`` (default 1).  A two-sided material (3DS
    ``MAT_TWO_SIDE``) or ``two_sided`` makes a 2D light two-sided."""
    pos, tri = obj.positions, obj.triangles
    if kind is None:
        kind = "omni" if is_closed(pos, tri) and signed_volume(pos, tri) > 0 else "area"
    e = obj.material.emission
    peak = float(e.max())
    color = e / peak if peak > 0 else np.ones(3)
    value = intensity if intensity is not None else (peak if peak > 0 else 1.0)
    two = (two_sided or obj.two_sided) and kind != "omni"
    return Light(obj.name, pos, tri, kind, two, angle, value, color)


# ---------------------------------------------------------------------------------------
# What a bare model gets: a light above it, a floor under it, a camera looking at it.

FLOOR_SCALE = 4.0  # the floor's side / the model's larger footprint extent
FLOOR_CELLS = 64  # cells per floor side: per-vertex shadows need vertices to land on
DEFAULT_VIEW = (45.0, 30.0)  # degrees: azimuth from the front (-y) towards +x, elevation
DEFAULT_FOV_Y = 40.0  # degrees
FRAME_FILL = 0.9  # the framed corners reach this fraction of the image's half-sizes


def _footprint(bounds: np.ndarray) -> tuple[np.ndarray, float]:
    """The (x, y) extents of ``bounds`` and the larger one (> 0 for any object: a mesh
    with area spans two axes)."""
    ext = bounds[1, :2] - bounds[0, :2]
    return ext, float(ext.max())


def _corners(bounds: np.ndarray) -> np.ndarray:
    """(8, 3) corners of (2, 3) bounds."""
    return np.array([[bounds[i, 0], bounds[j, 1], bounds[k, 2]]
                     for i in (0, 1) for j in (0, 1) for k in (0, 1)])


def _rectangle_view_factor(a: float, b: float, h: float) -> float:
    """View factor from a point to a parallel a x b rectangle centred h above it, facing
    it: the sum over the four (a/2) x (b/2) corner rectangles of the classic
    point-to-parallel-rectangle factor."""
    x, y = a / (2 * h), b / (2 * h)
    sx, sy = math.hypot(1.0, x), math.hypot(1.0, y)
    return 2 / math.pi * (x / sx * math.atan(y / sx) + y / sy * math.atan(x / sy))


def overhead_light(bounds: np.ndarray, kind: str = "area", angle: float = 180.0,
                  intensity: float | None = None, name: str = "default_light") -> Light:
    """The light a model without one gets, above ``bounds`` ((2, 3) world units, z up):
    centred over them at a height s above their top, s = their larger footprint (x, y)
    extent.  "area" (or "spot", narrowed to the full cone ``angle`` degrees): a rectangle
    of the footprint (each side at least s / 4) facing down; "omni": a sphere of radius
    s / 4.  ``intensity`` (emitted radiance) defaults to the value at which an
    upward-facing point at the middle of the top receives irradiance pi from it
    (unshadowed: a white surface there has radiance 1)."""
    ext, s = _footprint(bounds)
    centre = [*bounds.mean(axis=0)[:2], bounds[1, 2] + s]
    if kind == "omni":
        g = build("sphere", radius=s / 4, subdivisions=2, center=centre)
        calibrated = 16.0  # E = pi L (r / d)^2 from a sphere of radius r = d / 4
    else:
        a, b = np.maximum(ext, s / 4)
        g = build("quad", size=[a, b], center=centre, normal=[0.0, 0.0, -1.0])
        calibrated = 1.0 / _rectangle_view_factor(a, b, s)  # E = pi L F
    return Light(name, g.positions, g.triangles, kind, False, angle,
                 calibrated if intensity is None else intensity)


def ground_plane(bounds: np.ndarray, name: str = "floor") -> Object:
    """A floor under ``bounds`` ((2, 3) world units, z up), for contact shadows: a square
    in the plane z = their minimum, centred under them, ``FLOOR_SCALE`` times their
    larger footprint extent on a side, ``FLOOR_CELLS`` x ``FLOOR_CELLS`` cells, normal +z,
    the default grey material."""
    _, s = _footprint(bounds)
    c = bounds.mean(axis=0)
    g = build("plane", size=[FLOOR_SCALE * s] * 2, subdivisions=FLOOR_CELLS,
              center=[c[0], c[1], bounds[0, 2]])
    return g.to_object(name, Material(name=name))


def three_quarter_camera(bounds: np.ndarray, size: tuple[int, int] = (640, 480),
                   scene_bounds: np.ndarray | None = None) -> Camera:
    """A three-quarter view of ``bounds`` ((2, 3) world units, z up): from the front
    right and above (``DEFAULT_VIEW``: azimuth 45 degrees from -y towards +x, elevation
    30), looking at their centre, z up on screen, ``DEFAULT_FOV_Y`` vertical field of
    view, ``size`` (width, height) pixels, at the least distance at which every corner
    of ``bounds`` projects within ``FRAME_FILL`` of the image's half-width and
    half-height (and outside their bounding sphere).  ``far`` reaches the farthest corner
    of ``scene_bounds`` (default ``bounds``; pass the whole scene's so that a default
    light or floor is not clipped); ``near`` is far / 1000, or less so that no corner of
    ``bounds`` is clipped."""
    az, el = np.radians(DEFAULT_VIEW)
    back = np.array([np.cos(el) * np.sin(az), -np.cos(el) * np.cos(az), np.sin(el)])
    side = np.cross(-back, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    up = np.cross(side, -back)
    centre = bounds.mean(axis=0)
    q = _corners(bounds) - centre
    ty = math.tan(math.radians(DEFAULT_FOV_Y) / 2) * FRAME_FILL
    tx = ty * size[0] / size[1]
    # A corner at offset q from the centre is at depth dist - q . back from the eye.
    need = np.maximum(np.abs(q @ side) / tx, np.abs(q @ up) / ty) + q @ back
    radius = float(np.linalg.norm(bounds[1] - bounds[0])) / 2
    dist = max(float(need.max()), 1.1 * radius)
    eye = centre + dist * back
    far = float(((_corners(bounds if scene_bounds is None else scene_bounds) - eye)
                 @ -back).max()) * 1.01
    near = min(far / 1000, float((dist - q @ back).min()) / 2)
    return Camera(eye, centre, (0.0, 0.0, 1.0), DEFAULT_FOV_Y, near, far, tuple(size))


def _union(bounds: list[np.ndarray]) -> np.ndarray:
    b = np.array(bounds)
    return np.stack([b[:, 0].min(axis=0), b[:, 1].max(axis=0)])


def load_model_scene(path: str | Path, light_pattern: str | None = None, *,
                     up: str | None = None, **options: object) -> Scene:
    """A ``Scene`` of one model file (.3ds or any format trimesh loads), its coordinates
    rotated into the z-up world by its up axis (``up`` "y" or "z"; default by format,
    ``FORMAT_UP``); lights, default light, floor and camera as ``model_scene`` says
    (``options`` are its keywords)."""
    path = Path(path)
    pattern = _light_regex(light_pattern, path)  # a bad pattern fails before any loading
    why = "given" if up is not None else f"the default for {path.suffix.lower()} files"
    up = model_up(path, up)
    objects, camera = load_mesh_file(path, up)
    return model_scene(objects, camera, source=path, up=up, notes=(_up_note(up, why),),
                       light_pattern=pattern, **options)  # type: ignore[arg-type]


def _up_note(up: str, why: str) -> str:
    done = "rotated +y -> +z into the z-up world" if up == "y" else "coordinates as stored"
    return f"up axis {up} ({why}): {done}"


def from_trimesh(mesh_or_scene: object, *, name: str = "model", up: str = "z",
                 **options: object) -> Scene:
    """A ``Scene`` of a ``trimesh.Trimesh`` or ``trimesh.Scene`` in memory, read as a
    model file is (node transforms, materials, lights by emission or ``light_pattern``,
    the default light and camera, ``floor``: ``model_scene``'s keywords in
    ``options``).  Coordinates are world units; ``up`` is their up axis: "z" (taken as
    they are) or "y" (rotated +y -> +z; e.g. a scene trimesh loaded from glTF).  A bare
    mesh is one object called ``name``."""
    import trimesh

    if isinstance(mesh_or_scene, trimesh.Trimesh):
        loaded = trimesh.Scene()
        loaded.add_geometry(mesh_or_scene, node_name=name, geom_name=name)
    elif isinstance(mesh_or_scene, trimesh.Scene):
        loaded = mesh_or_scene
    else:
        raise SceneError("from_trimesh needs a trimesh.Trimesh or trimesh.Scene, got "
                         f"{type(mesh_or_scene).__name__}")
    up = model_up(None, up)
    return model_scene(trimesh_objects(loaded, name, up), up=up,
                       notes=(_up_note(up, "given" if up == "y" else "the default"),),
                       **options)  # type: ignore[arg-type]


def _light_regex(pattern: str | re.Pattern | None, path: Path | None) -> re.Pattern | None:
    if pattern is None or isinstance(pattern, re.Pattern):
        return pattern
    try:
        return re.compile(pattern)
    except (re.error, TypeError) as e:
        raise SceneError(f"light_pattern {pattern!r} is not a valid regular expression: {e}",
                         path=path, key="light_pattern") from None


def model_scene(objects: list[Object], camera: TdsCamera | None = None, *,
                source: Path | None = None, up: str = "z", notes: Sequence[str] = (),
                light_pattern: str | re.Pattern | None = None, light_kind: str | None = None,
                light_angle: float | None = None, light_intensity: float | None = None,
                two_sided_lights: bool = False, default_light: bool = True,
                floor: bool = False, use_camera: bool = True, default_camera: bool = False,
                camera_size: tuple[int, int] = (640, 480)) -> Scene:
    """The ``Scene`` of a model's ``objects`` (world coordinates, z up) and .3ds
    ``camera``: what ``load_mesh_file`` returns.

    Lights: every object whose material emits (``Material.emission`` > 0: OBJ/MTL
    ``Ke``, glTF ``emissiveFactor``, 3DS self-illumination x diffuse) and every object
    whose name matches the regular expression ``light_pattern`` (``re.search``) — never
    "the first object"; the rest are the objects.  ``light_kind`` forces "area" / "spot"
    / "omni" (default: omni for closed meshes, else area); ``light_angle``: a spot
    light's full cone in degrees (< 180, required for spot); ``light_intensity`` sets
    every light's radiance; ``two_sided_lights`` makes 2D lights two-sided.

    A model without lights gets ``overhead_light`` over its bounds (of ``light_kind``,
    default area; one-sided, facing down), or, with ``default_light=False``, a SceneError
    saying how to mark one.  ``floor``: add ``ground_plane`` under the model.  Camera:
    the .3ds camera when there is one and ``use_camera``; else, with ``default_camera``,
    ``three_quarter_camera`` framing the model (its objects and own lights); else none
    (global mode); ``camera_size`` pixels.  ``up`` records the model's up axis
    (``Scene.up``), ``source`` the file (named in errors); ``Scene.notes`` says what was
    picked and added, after ``notes`` (the caller's, e.g. how the up axis was chosen).
    """
    path = source
    pattern = _light_regex(light_pattern, path)
    if not objects:
        raise SceneError("the model has no objects", path=path)
    if light_kind == "spot" and light_angle is None:
        raise SceneError("a spot light needs light_angle, its full cone in degrees (< 180)",
                         path=path, key="light_angle")
    angle = 180.0 if light_angle is None else light_angle
    notes = list(notes)
    lights, rest, emissive, named = [], [], [], []
    for o in objects:
        by_name = pattern is not None and bool(pattern.search(o.name))
        if not (o.material.emissive or by_name):
            rest.append(o)
            continue
        try:
            lights.append(light_from_object(o, light_kind, light_intensity,
                                            two_sided_lights, angle))
        except SceneError as e:
            raise SceneError(e.detail, path=path) from None  # the detail names the light
        (named if by_name else emissive).append(o)
    if emissive:
        notes.append("lights from emissive materials: " + ", ".join(
            f"{o.name!r} (material {o.material.name!r})" for o in emissive))
    if named:
        notes.append(f"lights matching light_pattern {pattern.pattern!r}: "  # type: ignore[union-attr]
                     + ", ".join(repr(o.name) for o in named))
    mark = ("Mark one by giving its material an emission (OBJ/MTL `Ke r g b`, glTF "
            "emissiveFactor, 3DS self-illumination > 0), or pass a light_pattern regex "
            "matching light object names")
    model = _union([x.bounds for x in objects])
    taken = [o.name for o in objects]
    if not lights and not default_light:
        names = ", ".join(repr(o.name) for o in objects[:8])
        raise SceneError(f"the model has no light. {mark} (objects: {names}"
                         f"{', ...' if len(objects) > 8 else ''})", path=path)
    if not lights:
        try:
            lt = overhead_light(model, light_kind or "area", angle, light_intensity,
                                unique_names([*taken, "default_light"])[-1])
        except SceneError as e:
            raise SceneError(e.detail, path=path, key="light_angle") from None
        lights.append(lt)
        notes.append(f"no light in the model: added the default {lt.kind} light {lt.name!r} "
                     f"above it (centre {np.round(lt.center, 4).tolist()}, area "
                     f"{lt.area:.4g}, intensity {lt.intensity:.4g}). {mark}")
    if floor:
        ground = ground_plane(model, unique_names([*taken, "floor"])[-1])
        rest.append(ground)
        side = ground.bounds[1, 0] - ground.bounds[0, 0]
        notes.append(f"added the floor {ground.name!r}: {side:.4g} x {side:.4g} at z = "
                     f"{model[0, 2]:.4g}")
    if not rest:
        raise SceneError("every object of the model is a light: nothing receives light",
                         path=path)
    everything = _union([x.bounds for x in (*rest, *lights)])
    cam = None
    if use_camera and camera is not None:
        cam = camera_from_tds(camera, everything, camera_size, path, up)
    elif default_camera:
        cam = three_quarter_camera(model, camera_size, everything)
        notes.append(f"added the default camera: a three-quarter view of the model from "
                     f"{np.round(cam.eye, 4).tolist()}, {cam.size[0]}x{cam.size[1]}")
    try:
        return Scene(tuple(rest), tuple(lights), cam, path, up, tuple(notes))
    except SceneError as e:
        raise e.located(path) from None
