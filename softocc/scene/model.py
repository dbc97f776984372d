"""The scene model: materials, objects, lights, a camera, and the error every loader raises.

Conventions, everywhere in ``softocc.scene``:

- **Coordinates** are right-handed world coordinates in the scene's own length unit
  ("world units": whatever the file uses; nothing is rescaled).  The world is z-up:
  model files that are y-up (glTF by specification, OBJ and PLY by convention) are
  rotated +y -> +z on loading, and the defaults (``Camera.up``, the default camera,
  light and floor of model files) assume z up.
- **Triangles** are wound counter-clockwise seen from the side their normal points to
  (the front side); vertex normals agree with that winding.
- **Colors** are linear RGB floats in [0, 1], taken from files as stored (no sRGB
  decoding); **textures** are uint8 arrays as stored in the image file (sRGB by
  convention), row 0 = the top row of the image; **uvs** follow GL: (0, 0) is the
  bottom-left corner of the image, v grows upwards.
- **Angles** are degrees.

Every class validates on construction and keeps its arrays read-only, so a ``Scene`` that
exists is a valid scene: finite values, faces in range, unit normals, lights with area.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from ..geometry import (
    area_weighted_normals,
    is_closed,
    look_at,
    perspective,
    signed_volume,
    triangle_areas,
    triangle_cross,
)

LIGHT_KINDS = ("area", "spot", "omni")
UP_AXES = ("z", "y")  # model files' up axes; the world is z-up

# A unit vector is accepted when its length is within this of 1 (float64 work, so the
# tolerance only has to absorb normals written out in float32 by some file format).
UNIT_TOL = 1e-5


class SceneError(ValueError):
    """Bad scene input: the message names the file and, where known, the place in it.

    Attributes: ``detail`` (what is wrong), ``path`` (the file), ``key`` (a TOML key such
    as ``"object[2].color"``, or an object / material name), ``line`` (1-based line of a
    text file), ``chunk`` (a .3ds chunk id) and ``offset`` (byte offset of that chunk in
    the file).  ``str(e)`` is the whole message, e.g.
    ``scenes/a.toml: line 7, object[0].color: expected 3 numbers, got 2``.
    """

    def __init__(self, detail: str, *, path: str | Path | None = None, key: str | None = None,
                 line: int | None = None, chunk: int | None = None,
                 offset: int | None = None) -> None:
        self.detail = detail
        self.path = None if path is None else Path(path)
        self.key = key
        self.line = line
        self.chunk = chunk
        self.offset = offset
        super().__init__(self._message())

    def _message(self) -> str:
        where = []
        if self.line is not None:
            where.append(f"line {self.line}")
        if self.key:
            where.append(self.key)
        if self.chunk is not None:
            where.append(f"chunk 0x{self.chunk:04X}")
        if self.offset is not None:
            where.append(f"offset {self.offset}")
        head = [str(self.path)] if self.path is not None else []
        if where:
            head.append(", ".join(where))
        return ": ".join([*head, self.detail])

    def located(self, path: str | Path | None = None, key: str | None = None,
                line: int | None = None) -> SceneError:
        """This error placed in ``path`` at ``key`` / ``line``: fields it lacks are filled
        in; an error from another file (a mesh a scene refers to) is nested in the message
        of a new error about the referring file."""
        if path is not None and self.path is not None and Path(path) != self.path:
            return SceneError(str(self), path=path, key=key, line=line)
        if key is not None and self.key is not None and not self.key.startswith(key):
            key = f"{key}.{self.key}"
        return SceneError(self.detail, path=self.path if path is None else path,
                          key=self.key if key is None else key,
                          line=self.line if line is None else line,
                          chunk=self.chunk, offset=self.offset)

    def __reduce__(self) -> tuple:  # keyword-only arguments: pickle by the fields
        return (_rebuild_error, (self.detail, self.path, self.key, self.line, self.chunk,
                                 self.offset))


def _rebuild_error(detail: str, path: Path | None, key: str | None, line: int | None,
                   chunk: int | None, offset: int | None) -> SceneError:
    return SceneError(detail, path=path, key=key, line=line, chunk=chunk, offset=offset)


# ---------------------------------------------------------------------------------------
# Array validation shared by the loaders.


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True, order="C")
    a.setflags(write=False)
    return a


def as_vector(value: object, what: str, n: int = 3) -> np.ndarray:
    """``value`` as a read-only (n,) float64 array of finite numbers, or SceneError."""
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise SceneError(f"{what} must be {n} numbers, got {value!r}") from e
    if a.shape != (n,):
        raise SceneError(f"{what} must be {n} numbers, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise SceneError(f"{what} must be finite, got {a.tolist()}")
    return _frozen(a)


def as_positions(value: object, what: str = "positions") -> np.ndarray:
    """``value`` as a read-only (N, 3) float64 array of finite coordinates, N >= 1."""
    a = np.asarray(value)
    if a.dtype == object or a.dtype.kind not in "iuf":
        raise SceneError(f"{what} must be numbers, got dtype {a.dtype}")
    if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] == 0:
        raise SceneError(f"{what} must have shape (N, 3) with N >= 1, got {a.shape}")
    with np.errstate(over="ignore", invalid="ignore"):
        a = a.astype(np.float64)
    bad = ~np.isfinite(a).all(axis=1)
    if bad.any():
        raise SceneError(f"{what} hold {int(bad.sum())} non-finite (NaN or infinite) "
                         f"vertex coordinate(s), first at vertex {int(np.argmax(bad))}")
    return _frozen(a)


def as_triangles(value: object, n_vertices: int, what: str = "triangles") -> np.ndarray:
    """``value`` as a read-only (M, 3) int32 array of vertex indices in [0, n_vertices)."""
    a = np.asarray(value)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] == 0:
        raise SceneError(f"{what} must have shape (M, 3) with M >= 1, got {a.shape}")
    if a.dtype.kind not in "iu":
        if a.dtype.kind != "f" or not np.isfinite(a).all() or (a != np.round(a)).any():
            raise SceneError(f"{what} must be integer vertex indices, got dtype {a.dtype}")
    lo, hi = a.min(), a.max()
    if lo < 0 or hi >= n_vertices:
        bad = int(np.argmax(((a < 0) | (a >= n_vertices)).any(axis=1)))
        raise SceneError(f"{what} index out of range: face {bad} is {a[bad].tolist()}, "
                         f"but there are {n_vertices} vertices")
    return _frozen(a.astype(np.int32))


def _bounds(positions: np.ndarray) -> np.ndarray:
    return _frozen(np.stack([positions.min(axis=0), positions.max(axis=0)]))


def _v(a: np.ndarray) -> str:
    """A short vector for reprs: components to 4 significant digits."""
    return "[" + ", ".join(f"{x:.4g}" for x in np.asarray(a).reshape(-1)) + "]"


def _names(items: Sequence[object], limit: int = 4) -> str:
    names = [repr(x.name) for x in items[:limit]]  # type: ignore[attr-defined]
    return "[" + ", ".join(names) + (", ..." if len(items) > limit else "") + "]"


def _check_name(name: object, what: str) -> str:
    if not isinstance(name, str) or not name:
        raise SceneError(f"{what} name must be a non-empty string, got {name!r}")
    return name


def _check_number(value: object, what: str, lo: float = -math.inf, hi: float = math.inf,
                  lo_open: bool = False, hi_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise SceneError(f"{what} must be a number, got {value!r}")
    v = float(value)
    ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    if not ok:
        lb, rb = "(" if lo_open else "[", ")" if hi_open else "]"
        raise SceneError(f"{what} must lie in {lb}{lo:g}, {hi:g}{rb}, got {value!r}")
    return v


def _validate_mesh(item: object, kind: str) -> tuple[str, np.ndarray, np.ndarray]:
    """Check an Object's or Light's name, positions and triangles and store the validated
    arrays on it; returns (its description for messages, positions, triangles)."""
    _check_name(item.name, kind)  # type: ignore[attr-defined]
    w = f"{kind} {item.name!r}"  # type: ignore[attr-defined]
    pos = as_positions(item.positions, f"{w} positions")  # type: ignore[attr-defined]
    tri = as_triangles(item.triangles, len(pos), f"{w} triangles")  # type: ignore[attr-defined]
    object.__setattr__(item, "positions", pos)
    object.__setattr__(item, "triangles", tri)
    return w, pos, tri


def _check_color(value: object, what: str, hi: float = 1.0) -> np.ndarray:
    c = as_vector(value, what)
    if (c < 0).any() or (c > hi).any():
        rng = "[0, 1]" if hi == 1.0 else ">= 0"
        raise SceneError(f"{what} components must be {rng}, got {c.tolist()}")
    return c


# ---------------------------------------------------------------------------------------
# The model.


@dataclass(frozen=True, eq=False, repr=False)
class Material:
    """Surface appearance.

    ``color``: (3,) diffuse reflectance, linear RGB in [0, 1] (the texture, when there is
    one, replaces it where the object has uvs; ``color`` stays the untextured fallback).
    ``specular``: (3,) specular reflectance in [0, 1].  ``shininess``: Phong exponent >= 0
    (.3ds shininess percent p maps to 128 p / 100; OBJ ``Ns`` is used as is).
    ``texture``: (H, W, 3|4) uint8 image as stored in its file, row 0 = top, or None.
    ``emission``: (3,) emitted radiance per channel, >= 0 (what marks an emitter in model
    files).  ``texture_file``: where the texture was read from (informational, used by
    the .3ds exporter), or None.
    """

    name: str = "default"
    color: np.ndarray = field(default=(0.8, 0.8, 0.8))  # type: ignore[arg-type]  # a tuple, made an array on init
    specular: np.ndarray = field(default=(0.0, 0.0, 0.0))  # type: ignore[arg-type]  # a tuple, made an array on init
    shininess: float = 0.0
    texture: np.ndarray | None = None
    emission: np.ndarray = field(default=(0.0, 0.0, 0.0))  # type: ignore[arg-type]  # a tuple, made an array on init
    texture_file: Path | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        _check_name(self.name, "material")
        w = f"material {self.name!r}"
        set_(self, "color", _check_color(self.color, f"{w} color"))
        set_(self, "specular", _check_color(self.specular, f"{w} specular"))
        set_(self, "shininess", _check_number(self.shininess, f"{w} shininess", 0.0))
        set_(self, "emission", _check_color(self.emission, f"{w} emission", math.inf))
        if self.texture is not None:
            t = np.asarray(self.texture)
            if t.dtype != np.uint8 or t.ndim != 3 or t.shape[2] not in (3, 4) \
                    or t.shape[0] < 1 or t.shape[1] < 1:
                raise SceneError(f"{w} texture must be an (H, W, 3|4) uint8 image, got "
                                 f"{t.dtype} {t.shape}")
            set_(self, "texture", _frozen(t))
        if self.texture_file is not None:
            set_(self, "texture_file", Path(self.texture_file))

    @property
    def emissive(self) -> bool:
        """Whether the material emits light (any emission channel > 0)."""
        return bool((self.emission > 0).any())

    def __repr__(self) -> str:
        tex = "" if self.texture is None else \
            f", texture {self.texture.shape[1]}x{self.texture.shape[0]}"
        emit = f", emission {_v(self.emission)}" if self.emissive else ""
        return f"Material({self.name!r}, color {_v(self.color)}{tex}{emit})"

    def replace(self, **changes: object) -> Material:
        """A copy with some fields changed (validated again)."""
        fields = {k: getattr(self, k) for k in ("name", "color", "specular", "shininess",
                                                 "texture", "emission", "texture_file")}
        fields.update(changes)
        return Material(**fields)  # type: ignore[arg-type]


@dataclass(frozen=True, eq=False, repr=False)
class Object:
    """A receiving / occluding triangle mesh.

    ``positions``: (N, 3) float64 world coordinates.  ``triangles``: (M, 3) int32 indices,
    counter-clockwise seen from the front.  ``normals``: (N, 3) unit vertex normals; when
    None they are computed area-weighted from the triangles (the .3ds reader passes
    normals split by smoothing groups).  ``uvs``: (N, 2) texture coordinates or None.
    ``two_sided``: the surface is a thin sheet whose back faces count too (3DS
    ``MAT_TWO_SIDE``, TOML ``two_sided``).
    """

    name: str
    positions: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray | None = None
    uvs: np.ndarray | None = None
    material: Material = field(default_factory=Material)
    two_sided: bool = False

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        w, pos, tri = _validate_mesh(self, "object")
        area = float(triangle_areas(pos, tri).sum())
        if not (area > 0 and math.isfinite(area)):
            raise SceneError(f"{w} has no area (every triangle is degenerate), or its "
                             f"coordinates overflow: total area {area}")
        if self.normals is None:
            set_(self, "normals", _frozen(area_weighted_normals(pos, tri)))
        else:
            n = np.asarray(self.normals, dtype=np.float64)
            if n.shape != pos.shape or not np.isfinite(n).all():
                raise SceneError(f"{w} normals must be finite with shape {pos.shape}, "
                                 f"got {n.shape}")
            err = np.abs(np.linalg.norm(n, axis=1) - 1.0)
            if (err > UNIT_TOL).any():
                raise SceneError(f"{w} normals must be unit vectors; vertex "
                                 f"{int(np.argmax(err))} has length "
                                 f"{np.linalg.norm(n[np.argmax(err)]):.6g}")
            set_(self, "normals", _frozen(n))
        if self.uvs is not None:
            uv = np.asarray(self.uvs, dtype=np.float64)
            if uv.shape != (len(pos), 2) or not np.isfinite(uv).all():
                raise SceneError(f"{w} uvs must be finite with shape ({len(pos)}, 2), "
                                 f"got {uv.shape}")
            set_(self, "uvs", _frozen(uv))
        if not isinstance(self.material, Material):
            raise SceneError(f"{w} material must be a Material, got {self.material!r}")
        if self.material.texture is not None and self.uvs is None:
            raise SceneError(f"{w} has a texture (material {self.material.name!r}) but no uvs")
        set_(self, "two_sided", bool(self.two_sided))

    @cached_property
    def bounds(self) -> np.ndarray:
        """(2, 3) axis-aligned bounds: [min xyz, max xyz] in world units."""
        return _bounds(self.positions)

    @cached_property
    def area(self) -> float:
        """Total surface area in square world units."""
        return float(triangle_areas(self.positions, self.triangles).sum())

    def __repr__(self) -> str:
        return (f"Object({self.name!r}, {len(self.positions)} vertices, "
                f"{len(self.triangles)} triangles, material {self.material.name!r}"
                f"{', textured' if self.material.texture is not None else ''}"
                f"{', two-sided' if self.two_sided else ''}, bounds "
                f"{_v(self.bounds[0])}..{_v(self.bounds[1])})")


@dataclass(frozen=True, eq=False, repr=False)
class Light:
    """An emitter: any triangle mesh.

    ``kind``: ``"area"`` — a one-sided 2D emitter radiating into the half space its
    normal points to (``angle`` must be 180); ``"spot"`` — an area light whose emission is
    limited to a cone of full ``angle`` < 180 degrees about its normal; ``"omni"`` — a
    volume light, a closed outward-wound mesh emitting from its whole surface (no normal,
    ``angle`` 180, never two-sided).  ``two_sided``: a 2D light that also emits from its
    back: two sources back to back.  ``intensity``: emitted radiance (> 0, the scene's
    radiance unit) scaling ``color`` (3,), linear RGB >= 0.

    Derived: ``center`` (area-weighted centroid), ``normal`` (area-weighted mean of the
    face normals, unit; None for omni lights), ``area``, ``bounds``.
    """

    name: str
    positions: np.ndarray
    triangles: np.ndarray
    kind: str = "area"
    two_sided: bool = False
    angle: float = 180.0
    intensity: float = 1.0
    color: np.ndarray = field(default=(1.0, 1.0, 1.0))  # type: ignore[arg-type]  # a tuple, made an array on init

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        w, pos, tri = _validate_mesh(self, "light")
        if self.kind not in LIGHT_KINDS:
            raise SceneError(f"{w} kind must be one of {LIGHT_KINDS}, got {self.kind!r}")
        if not isinstance(self.two_sided, (bool, np.bool_)):
            raise SceneError(f"{w} two_sided must be true or false, got {self.two_sided!r}")
        set_(self, "two_sided", bool(self.two_sided))
        angle = _check_number(self.angle, f"{w} angle", 0.0, 180.0, lo_open=True)
        set_(self, "angle", angle)
        set_(self, "intensity", _check_number(self.intensity, f"{w} intensity", 0.0,
                                              lo_open=True))
        color = _check_color(self.color, f"{w} color", math.inf)
        if not (color > 0).any():
            raise SceneError(f"{w} color is black")
        set_(self, "color", color)
        area = self.area
        if not (area > 0 and math.isfinite(area)):
            raise SceneError(f"{w} has zero area (every triangle is degenerate) or its "
                             f"coordinates overflow: area {area}")
        if self.kind == "spot" and angle >= 180.0:
            raise SceneError(f"{w} is a spot light: its angle must be < 180 degrees, got "
                             f"{angle:g}")
        if self.kind != "spot" and angle != 180.0:
            raise SceneError(f"{w} is an {self.kind} light: angle must be 180 (a narrower "
                             f"cone is kind = \"spot\"), got {angle:g}")
        if self.kind == "omni":
            if self.two_sided:
                raise SceneError(f"{w} is an omni light: it emits everywhere and cannot be "
                                 "two-sided")
            if not is_closed(pos, tri):
                raise SceneError(f"{w} is an omni light but its mesh is not closed (every "
                                 "edge must join exactly two consistently wound triangles)")
            if signed_volume(pos, tri) <= 0:
                raise SceneError(f"{w} is an omni light but its mesh faces inwards "
                                 "(negative volume): reverse the winding")
        else:
            s = triangle_cross(pos, tri).sum(axis=0)
            if not np.linalg.norm(s) / 2 > 1e-6 * area:
                raise SceneError(f"{w} is an {self.kind} light but its faces have no net "
                                 "direction (a closed mesh?): use kind = \"omni\"")

    @cached_property
    def area(self) -> float:
        """Emitting area in square world units (one side)."""
        return float(triangle_areas(self.positions, self.triangles).sum())

    @cached_property
    def center(self) -> np.ndarray:
        """(3,) area-weighted centroid of the triangles, world units."""
        a = triangle_areas(self.positions, self.triangles)
        c = self.positions[self.triangles].mean(axis=1)
        return _frozen((a[:, None] * c).sum(axis=0) / a.sum())

    @cached_property
    def normal(self) -> np.ndarray | None:
        """(3,) unit area-weighted mean face normal (the front side) of an area or spot
        light; None for an omni light."""
        if self.kind == "omni":
            return None
        s = triangle_cross(self.positions, self.triangles).sum(axis=0)
        return _frozen(s / np.linalg.norm(s))

    @cached_property
    def bounds(self) -> np.ndarray:
        """(2, 3) axis-aligned bounds: [min xyz, max xyz] in world units."""
        return _bounds(self.positions)

    def __repr__(self) -> str:
        kind = self.kind + (" two-sided" if self.two_sided else "")
        cone = f" {self.angle:g} deg" if self.kind == "spot" else ""
        normal = "" if self.normal is None else f", normal {_v(self.normal)}"
        return (f"Light({self.name!r}, {kind}{cone}, {len(self.triangles)} triangles, area "
                f"{self.area:.4g}, intensity {self.intensity:g}, color {_v(self.color)}, "
                f"centre {_v(self.center)}{normal})")


@dataclass(frozen=True, eq=False, repr=False)
class Camera:
    """A pinhole camera (GL conventions: looks down its -z, y up on screen).

    ``eye``, ``target``: (3,) world positions; ``up``: (3,) world direction that appears
    up on screen (not parallel to the view direction); ``fov_y``: vertical field of view,
    degrees in (0, 180); ``near``, ``far``: clip distances, 0 < near < far, world units;
    ``size``: (width, height) of the image in pixels.
    """

    eye: np.ndarray
    target: np.ndarray
    up: np.ndarray = field(default=(0.0, 0.0, 1.0))  # type: ignore[arg-type]  # a tuple, made an array on init
    fov_y: float = 45.0
    near: float = 0.05
    far: float = 100.0
    size: tuple[int, int] = (640, 480)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        eye = as_vector(self.eye, "camera eye")
        target = as_vector(self.target, "camera target")
        up = as_vector(self.up, "camera up")
        set_(self, "eye", eye)
        set_(self, "target", target)
        set_(self, "up", up)
        d = target - eye
        if not np.linalg.norm(d) > 0:
            raise SceneError("camera eye and target are the same point")
        c = np.linalg.norm(np.cross(d / np.linalg.norm(d), up))
        if not np.linalg.norm(up) > 0 or not c > 1e-6 * np.linalg.norm(up):
            raise SceneError(f"camera up {up.tolist()} is zero or parallel to the view "
                             "direction")
        set_(self, "fov_y", _check_number(self.fov_y, "camera fov_y", 0.0, 180.0, True, True))
        set_(self, "near", _check_number(self.near, "camera near", 0.0, lo_open=True))
        set_(self, "far", _check_number(self.far, "camera far", self.near, lo_open=True))
        size = tuple(self.size)
        if len(size) != 2 or not all(isinstance(v, (int, np.integer))
                                     and not isinstance(v, bool) and 1 <= v <= 65536
                                     for v in size):
            raise SceneError(f"camera size must be two integers (width, height) in pixels, "
                             f"1..65536, got {self.size!r}")
        set_(self, "size", (int(size[0]), int(size[1])))

    def __repr__(self) -> str:
        return (f"Camera(eye {_v(self.eye)}, target {_v(self.target)}, up {_v(self.up)}, "
                f"fov_y {self.fov_y:g}, near {self.near:.4g}, far {self.far:.4g}, "
                f"{self.size[0]}x{self.size[1]})")

    @property
    def aspect(self) -> float:
        """Width / height."""
        return self.size[0] / self.size[1]

    def view_matrix(self) -> np.ndarray:
        """(4, 4) world -> eye matrix (gluLookAt): eye at the origin looking down -z."""
        f = self.target - self.eye
        return look_at(self.eye, f / np.linalg.norm(f), self.up)

    def projection_matrix(self) -> np.ndarray:
        """(4, 4) eye -> clip matrix (gluPerspective with ``fov_y``, ``aspect``, near,
        far); depth maps to NDC [-1, 1]."""
        return perspective(np.tan(np.radians(self.fov_y) / 2), self.near, self.far,
                           self.aspect)


@dataclass(frozen=True, eq=False, repr=False)
class Scene:
    """Objects, lights, and an optional camera.

    ``objects``: receivers and occluders; ``lights``: at least one (a light is not also
    an object); ``camera``: None runs the scene in "global" mode (every vertex),
    otherwise "perspective" mode (what the camera sees); ``source``: the file it was
    loaded from, or None.  Names are unique across objects and lights.  ``up``: the up
    axis of the source model's own coordinates, "z" or "y" (a y-up model was rotated
    +y -> +z into the z-up world: ``softocc.scene.loaders.Y_UP``); ``notes``: what the
    loader assumed or added (up axis, default light, camera or floor), one line each.
    """

    objects: tuple[Object, ...]
    lights: tuple[Light, ...]
    camera: Camera | None = None
    source: Path | None = None
    up: str = "z"
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        objects: tuple[Object, ...] = tuple(self.objects)
        lights: tuple[Light, ...] = tuple(self.lights)
        if not all(isinstance(o, Object) for o in objects):
            raise SceneError("scene objects must be Object instances")
        if not all(isinstance(lt, Light) for lt in lights):
            raise SceneError("scene lights must be Light instances")
        if self.camera is not None and not isinstance(self.camera, Camera):
            raise SceneError(f"scene camera must be a Camera or None, got {self.camera!r}")
        if not objects:
            raise SceneError("the scene has no objects")
        if not lights:
            raise SceneError("the scene has no lights")
        seen: set[str] = set()
        named: tuple[Object | Light, ...] = (*objects, *lights)
        for x in named:
            if x.name in seen:
                raise SceneError(f"the name {x.name!r} is used twice (names of objects and "
                                 "lights must be unique)")
            seen.add(x.name)
        set_(self, "objects", objects)
        set_(self, "lights", lights)
        if self.source is not None:
            set_(self, "source", Path(self.source))
        if self.up not in UP_AXES:
            raise SceneError(f"scene up must be one of {UP_AXES}, got {self.up!r}")
        notes = tuple(self.notes)
        if not all(isinstance(n, str) for n in notes):
            raise SceneError("scene notes must be strings")
        set_(self, "notes", notes)

    def __repr__(self) -> str:
        b = self.bounds
        cam = "no camera" if self.camera is None else \
            f"camera {self.camera.size[0]}x{self.camera.size[1]}"
        src = "" if self.source is None else f", source {str(self.source)!r}"
        return (f"Scene({len(self.objects)} objects {_names(self.objects)}, "
                f"{len(self.lights)} lights {_names(self.lights)}, {self.triangle_count} "
                f"triangles, {self.vertex_count} vertices, {cam}, up {self.up}, bounds "
                f"{_v(b[0])}..{_v(b[1])}{src})")

    @property
    def mode(self) -> str:
        """"perspective" when the scene has a camera, else "global"."""
        return "perspective" if self.camera is not None else "global"

    @cached_property
    def bounds(self) -> np.ndarray:
        """(2, 3) axis-aligned bounds of every object and light, world units."""
        items: tuple[Object | Light, ...] = (*self.objects, *self.lights)
        b = np.array([x.bounds for x in items])
        return _frozen(np.stack([b[:, 0].min(axis=0), b[:, 1].max(axis=0)]))

    @property
    def triangle_count(self) -> int:
        """Triangles of the objects (lights not counted)."""
        return sum(len(o.triangles) for o in self.objects)

    @property
    def vertex_count(self) -> int:
        """Vertices of the objects (lights not counted)."""
        return sum(len(o.positions) for o in self.objects)

    def summary(self) -> str:
        """One line: mode, objects, triangles, vertices, lights by kind."""
        kinds: dict[str, int] = {}
        for lt in self.lights:
            k = f"{lt.kind}{' two-sided' if lt.two_sided else ''}"
            kinds[k] = kinds.get(k, 0) + 1
        lights = ", ".join(f"{n} {k}" for k, n in kinds.items())
        return (f"{self.mode} mode: {len(self.objects)} objects, {self.triangle_count} "
                f"triangles, {self.vertex_count} vertices; {len(self.lights)} lights "
                f"({lights})")


def unique_names(names: Iterable[str]) -> list[str]:
    """``names`` with repeats made unique by a ``#2``, ``#3``... suffix (first kept)."""
    out: list[str] = []
    used: set[str] = set()
    for n in names:
        cand, k = n, 1
        while cand in used:
            k += 1
            cand = f"{n}#{k}"
        used.add(cand)
        out.append(cand)
    return out
