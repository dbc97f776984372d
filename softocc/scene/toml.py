"""TOML scene files: ``load_toml(path) -> Scene``.

A scene file has an optional ``[camera]`` table, ``[[object]]`` tables (at least one) and
``[[light]]`` tables (at least one), an optional top-level ``description`` string and an
optional top-level ``up`` ("y" | "z": the up axis of every mesh file in the scene that
does not give its own), and optional ``[[animation]]`` tables (``softocc.scene.animation``;
``load_toml`` gives the scene as placed, without them).
Every key is checked: an unknown key, a wrong type or value, a missing or broken file is a
``SceneError`` naming the scene file, the key (``object[2].color``; indices count from 0
in file order) and its line.  Paths are relative to the scene file.

``[camera]``: ``eye``, ``target`` (required), ``up`` [0, 0, 1], ``fov_y`` 45 (degrees,
vertical), ``near`` 0.05, ``far`` 100, ``size`` [640, 480] (pixels).

``[[object]]``: exactly one of ``mesh = "file"`` (any format trimesh loads, or .3ds; a
file of several meshes gives several objects named ``name:part``) or ``primitive =
"box" | "plane" | "quad" | "disk" | "sphere" | "cylinder" | "terrain"`` with that
primitive's parameters (see ``softocc.scene.primitives``); ``name``; placement by
``translate`` [x, y, z], ``rotate`` [degrees about x, y, z, applied in that order],
``scale`` (number or [x, y, z]) — applied scale, rotate, translate — or a full row-major
4x4 affine ``transform`` (not combined with the others); material ``color`` [0.8, 0.8,
0.8], ``specular`` [0, 0, 0], ``shininess`` 0 (Phong exponent), ``texture = "file.png"``
(needs uvs); ``two_sided`` false.  For a mesh file, material keys given override the
file's materials, keys not given keep them; a mesh file's own camera is ignored and its
emissive parts stay objects (a TOML scene's camera and lights are its own tables).
``up`` ("y" | "z", mesh files only; default the scene's ``up``, else the file format's:
y for glTF, OBJ and PLY, z for .3ds, STL and the rest) is the up axis of the file's
coordinates: a y-up mesh is rotated +y -> +z into the scene's z-up world before its
placement keys apply.

``[[light]]``: ``primitive`` or ``mesh`` as for objects (any triangle mesh is a light),
the same placement keys and ``name``; ``kind`` "area" | "spot" | "omni" (default: omni
for a closed mesh, else area); ``two_sided`` false; ``angle`` 180 (full cone, degrees;
< 180 only for spot); ``intensity`` 1 (emitted radiance); ``color`` [1, 1, 1].  A light
is not also listed among the objects.

Scales and units: the world is right-handed and z-up; lengths are in whatever unit the
scene is written in, and mesh files keep theirs — nothing is rescaled, so a mesh in
centimetres in a scene in metres needs ``scale = 0.01``.  Angles are degrees, sizes in
pixels, colors linear RGB; ``intensity`` is emitted radiance in an arbitrary unit, and
irradiance comes out in that unit times steradians (pi x intensity under a light that
fills the hemisphere).
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import numpy as np

from ..geometry import compose, is_closed, signed_volume
from .loaders import load_mesh_file, load_texture
from .model import (
    LIGHT_KINDS,
    UP_AXES,
    Camera,
    Light,
    Material,
    Object,
    Scene,
    SceneError,
    unique_names,
)
from .primitives import PRIMITIVES, Geometry, apply_transform, build

# "animation": keyframes, read by softocc.scene.animation (a static load is the rest pose).
TOP_KEYS = ("camera", "object", "light", "description", "up", "animation")
CAMERA_KEYS = ("eye", "target", "up", "fov_y", "near", "far", "size")
PLACEMENT_KEYS = ("translate", "rotate", "scale", "transform")
OBJECT_KEYS = ("name", "mesh", "primitive", "color", "specular", "shininess", "texture",
               "two_sided", "up", *PLACEMENT_KEYS)
LIGHT_KEYS = ("name", "mesh", "primitive", "kind", "two_sided", "angle", "intensity",
              "color", "up", *PLACEMENT_KEYS)

_HEADER_ARRAY = re.compile(r"\[\[\s*([^\]]+?)\s*\]\]")
_HEADER_TABLE = re.compile(r"\[\s*([^\]]+?)\s*\]")
_BARE = r"""(?:[A-Za-z0-9_-]+|"[^"]*"|'[^']*')"""
_KEY = re.compile(rf"({_BARE}(?:\s*\.\s*{_BARE})*)\s*=")
_STRINGS = re.compile(r""""(?:[^"\\]|\\.)*"|'[^']*'""")


def _unquote(dotted: str) -> str:
    return ".".join(p.strip().strip("\"'") for p in dotted.split("."))


def key_lines(text: str) -> dict[str, int]:
    """1-based line of each table and key of a TOML text, by the names errors use:
    ``camera``, ``camera.eye``, ``object[0]``, ``object[0].color``, ``description``.
    A light scanner (the text is already known to parse): it follows table headers and
    skips the continuation lines of multi-line arrays and strings."""
    out: dict[str, int] = {}
    counts: dict[str, int] = {}
    table = ""
    depth = 0  # open brackets of a multi-line value
    in_string = None  # the delimiter of an open multi-line string
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if in_string is not None:
            if in_string in line:
                in_string = None
            continue
        if depth > 0:
            body = _STRINGS.sub("", line).split("#", 1)[0]
            depth += body.count("[") - body.count("]")
            continue
        if not line or line.startswith("#"):
            continue
        m = _HEADER_ARRAY.match(line)
        if m:
            name = _unquote(m.group(1))
            counts[name] = counts.get(name, -1) + 1
            table = f"{name}[{counts[name]}]"
            out.setdefault(table, n)
            continue
        m = _HEADER_TABLE.match(line)
        if m:
            name = _unquote(m.group(1))
            head, _, rest = name.partition(".")
            table = f"{head}[{counts[head]}].{rest}" if rest and head in counts else name
            out.setdefault(table, n)
            continue
        m = _KEY.match(line)
        if m:
            key = _unquote(m.group(1))
            out.setdefault(f"{table}.{key}" if table else key, n)
            value = line[m.end():]
            for delim in ('"""', "'''"):
                if value.count(delim) == 1:
                    in_string = delim
            if in_string is None:
                body = _STRINGS.sub("", value).split("#", 1)[0]
                depth = max(0, body.count("[") - body.count("]"))
    return out


class _Doc:
    """A scene file being read: places errors at keys and lines."""

    def __init__(self, path: Path, text: str) -> None:
        self.path = path
        self.lines = key_lines(text)

    def line(self, key: str | None) -> int | None:
        while key:
            if key in self.lines:
                return self.lines[key]
            key = key.rpartition(".")[0] if "." in key else ""
        return None

    def error(self, detail: str, key: str) -> SceneError:
        return SceneError(detail, path=self.path, key=key, line=self.line(key))

    def relocate(self, e: SceneError, prefix: str, default_key: str | None = None
                 ) -> SceneError:
        """An error raised while reading table ``prefix`` placed in this file."""
        if e.path is not None and e.path != self.path:  # from a file the scene refers to
            key = f"{prefix}.{default_key or 'mesh'}"
            return SceneError(str(e), path=self.path, key=key, line=self.line(key))
        key = e.key or default_key
        key = prefix if not key else key if key.startswith(prefix) else f"{prefix}.{key}"
        return SceneError(e.detail, path=self.path, key=key, line=self.line(key))


# ---------------------------------------------------------------------------------------
# Typed values.


def _is_num(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _number(t: dict, key: str, default: float, lo: float = -math.inf, hi: float = math.inf,
            lo_open: bool = False, hi_open: bool = False) -> float:
    v = t.get(key, default)
    if not _is_num(v) or not math.isfinite(v):
        raise SceneError(f"expected a number, got {v!r}", key=key)
    ok = (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    if not ok:
        lb, rb = "(" if lo_open else "[", ")" if hi_open else "]"
        raise SceneError(f"must lie in {lb}{lo:g}, {hi:g}{rb}, got {v!r}", key=key)
    return float(v)


def _vector(t: dict, key: str, default: object, n: int = 3) -> np.ndarray:
    v = t.get(key, default)
    if not isinstance(v, list) or len(v) != n or not all(_is_num(x) and math.isfinite(x)
                                                         for x in v):
        raise SceneError(f"expected {n} numbers, got {v!r}", key=key)
    return np.array(v, dtype=np.float64)


def _color(t: dict, key: str, default: object, hi: float = 1.0) -> np.ndarray:
    c = _vector(t, key, default)
    if (c < 0).any() or (c > hi).any():
        rng = "in [0, 1]" if hi == 1.0 else ">= 0"
        raise SceneError(f"components must be {rng}, got {c.tolist()}", key=key)
    return c


def _string(t: dict, key: str) -> str:
    v = t[key]
    if not isinstance(v, str) or not v:
        raise SceneError(f"expected a non-empty string, got {v!r}", key=key)
    return v


def _bool(t: dict, key: str, default: bool) -> bool:
    v = t.get(key, default)
    if not isinstance(v, bool):
        raise SceneError(f"expected true or false, got {v!r}", key=key)
    return v


def _placement(t: dict) -> np.ndarray | None:
    """The (4, 4) placement of a table, or None when it has none."""
    if "transform" in t:
        others = [k for k in ("translate", "rotate", "scale") if k in t]
        if others:
            raise SceneError(f"transform cannot be combined with {', '.join(others)} (put "
                             "everything in the matrix)", key="transform")
        v = t["transform"]
        if not isinstance(v, list) or len(v) != 4 or not all(
                isinstance(r, list) and len(r) == 4 and all(_is_num(x) and math.isfinite(x)
                                                            for x in r) for r in v):
            raise SceneError("expected a 4x4 matrix: four rows of four numbers",
                             key="transform")
        return np.array(v, dtype=np.float64)
    if not any(k in t for k in ("translate", "rotate", "scale")):
        return None
    scale = None
    if "scale" in t:
        s = t["scale"]
        scale = np.full(3, float(s)) if _is_num(s) and math.isfinite(s) \
            else _vector(t, "scale", None)
        if (scale == 0).any():
            raise SceneError(f"scale must not be zero, got {s!r}", key="scale")
    return compose(_vector(t, "translate", [0, 0, 0]) if "translate" in t else None,
                   _vector(t, "rotate", [0, 0, 0]) if "rotate" in t else None, scale)


def _place(g: Geometry, m: np.ndarray | None, t: dict) -> Geometry:
    if m is None:
        return g
    try:
        return apply_transform(g, m)
    except SceneError as e:
        key = "transform" if "transform" in t else "scale" if "scale" in t else "rotate"
        raise SceneError(e.detail, key=key) from None


def _check_keys(doc: _Doc, t: object, allowed: tuple[str, ...], prefix: str,
                extra: tuple[str, ...] = ()) -> dict:
    if not isinstance(t, dict):
        raise doc.error(f"expected a table, got {t!r}", prefix)
    for k in t:
        if k not in allowed and k not in extra:
            hint = sorted(set(allowed) | set(extra))
            raise doc.error(f"unknown key {k!r}; expected one of {hint}", f"{prefix}.{k}")
    return t


def _source(doc: _Doc, t: dict, keys: tuple[str, ...], prefix: str) -> tuple[str, str]:
    """("mesh" | "primitive", its value), checking that exactly one is given."""
    has = [k for k in ("mesh", "primitive") if k in t]
    if len(has) != 1:
        raise doc.error("give exactly one of mesh = \"file\" or primitive = \"name\""
                        + (" (both given)" if len(has) == 2 else ""), prefix)
    key = has[0]
    value = t[key]
    if not isinstance(value, str) or not value:
        raise doc.error(f"expected a non-empty string, got {value!r}", f"{prefix}.{key}")
    if key == "primitive" and value not in PRIMITIVES:
        raise doc.error(f"unknown primitive {value!r}; expected one of {sorted(PRIMITIVES)}",
                        f"{prefix}.primitive")
    if key == "primitive":
        params = PRIMITIVES[value].params
        _check_keys(doc, t, keys, prefix, tuple(params))
    else:
        _check_keys(doc, t, keys, prefix)
    return key, value


def _primitive(t: dict, keys: tuple[str, ...], name: str) -> Geometry:
    params = {k: v for k, v in t.items() if k not in keys}
    return build(name, **params)


def _up(t: dict, default: str | None) -> str | None:
    """A table's ``up`` ("y" or "z"), else ``default`` (None: by the mesh file's format)."""
    v = t.get("up", default)
    if v is not None and v not in UP_AXES:
        raise SceneError(f"expected one of {list(UP_AXES)}, got {v!r}", key="up")
    return v


def _mesh(doc: _Doc, t: dict, up: str | None) -> list[Object]:
    f = doc.path.parent / t["mesh"]
    objects, _ = load_mesh_file(f, _up(t, up))
    return objects


def _no_up(t: dict) -> None:
    if "up" in t:
        raise SceneError("up applies to mesh files; primitives are built in the scene's "
                         "z-up world", key="up")


# ---------------------------------------------------------------------------------------
# Tables.


def _camera(doc: _Doc, t: object) -> Camera:
    t = _check_keys(doc, t, CAMERA_KEYS, "camera")
    for k in ("eye", "target"):
        if k not in t:
            raise doc.error(f"the camera needs {k}", "camera")
    try:
        eye = _vector(t, "eye", None)
        target = _vector(t, "target", None)
        up = _vector(t, "up", [0, 0, 1])
        if np.array_equal(eye, target):
            raise SceneError("target is the same point as eye", key="target")
        d = (target - eye) / np.linalg.norm(target - eye)
        if not np.linalg.norm(np.cross(d, up)) > 1e-6 * np.linalg.norm(up):
            raise SceneError(f"up {up.tolist()} is zero or parallel to the view direction",
                             key="up")
        fov = _number(t, "fov_y", 45.0, 0.0, 180.0, True, True)
        near = _number(t, "near", 0.05, 0.0, lo_open=True)
        far = _number(t, "far", 100.0, near, lo_open=True)
        size = t.get("size", [640, 480])
        if not isinstance(size, list) or len(size) != 2 or not all(
                isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 65536
                for v in size):
            raise SceneError(f"expected [width, height] in pixels (integers 1..65536), got "
                             f"{size!r}", key="size")
        return Camera(eye, target, up, fov, near, far, (size[0], size[1]))
    except SceneError as e:
        raise doc.relocate(e, "camera") from None


def _material(doc: _Doc, t: dict, prefix: str, name: str, base: Material | None,
              has_uvs: bool) -> Material:
    """The table's material: its keys over ``base`` (a mesh file's) or the defaults."""
    m = base or Material(name=name)
    changes: dict[str, object] = {}
    if "color" in t:
        changes["color"] = _color(t, "color", None)
    if "specular" in t:
        changes["specular"] = _color(t, "specular", None)
    if "shininess" in t:
        changes["shininess"] = _number(t, "shininess", 0.0, 0.0)
    if "texture" in t:
        file = _string(t, "texture")
        if not has_uvs:
            raise SceneError("this mesh has no uvs to map a texture with (box, plane, quad, "
                             "disk and terrain have uvs)", key="texture")
        key = f"{prefix}.texture"
        changes["texture"], changes["texture_file"] = load_texture(
            file, doc.path.parent, path=doc.path, key=key, line=doc.line(key))
    return m.replace(**changes) if changes else m


def _objects(doc: _Doc, i: int, t: object, up: str | None) -> tuple[list[Object], bool]:
    """The objects of ``[[object]]`` number ``i`` and whether its name was given; ``up``:
    the scene's default up axis of mesh files."""
    prefix = f"object[{i}]"
    src, value = _source(doc, t, OBJECT_KEYS, prefix)
    assert isinstance(t, dict)
    try:
        explicit = "name" in t
        name = _string(t, "name") if explicit else (value if src == "primitive"
                                                    else Path(value).stem)
        two = _bool(t, "two_sided", False)
        m = _placement(t)
        if src == "primitive":
            _no_up(t)
            g = _place(_primitive(t, OBJECT_KEYS, value), m, t)
            mat = _material(doc, t, prefix, name, None, g.uvs is not None)
            return [g.to_object(name, mat, two)], explicit
        out = []
        parts = _mesh(doc, t, up)
        for part in parts:
            g = _place(Geometry(part.positions, part.triangles, part.normals, part.uvs), m, t)
            mat = _material(doc, t, prefix, name, part.material, g.uvs is not None)
            pname = name if len(parts) == 1 else f"{name}:{part.name}"
            out.append(g.to_object(pname, mat, two or part.two_sided))
        return out, explicit
    except SceneError as e:
        raise doc.relocate(e, prefix, src) from None


def _light(doc: _Doc, i: int, t: object, up: str | None) -> tuple[Light, bool]:
    prefix = f"light[{i}]"
    src, value = _source(doc, t, LIGHT_KEYS, prefix)
    assert isinstance(t, dict)
    try:
        explicit = "name" in t
        name = _string(t, "name") if explicit else f"light{i}"
        m = _placement(t)
        if src == "primitive":
            _no_up(t)
            g = _place(_primitive(t, LIGHT_KEYS, value), m, t)
            pos, tri = g.positions, g.triangles
        else:
            parts = [_place(Geometry(p.positions, p.triangles, p.normals, p.uvs), m, t)
                     for p in _mesh(doc, t, up)]
            offsets = np.cumsum([0] + [len(p.positions) for p in parts[:-1]])
            pos = np.vstack([p.positions for p in parts])
            tri = np.vstack([p.triangles + o for p, o in zip(parts, offsets, strict=True)])
        kind = t.get("kind")
        if kind is None:
            kind = "omni" if is_closed(pos, tri) and signed_volume(pos, tri) > 0 else "area"
        elif kind not in LIGHT_KINDS:
            raise SceneError(f"unknown light kind {kind!r}; expected one of {LIGHT_KINDS}",
                             key="kind")
        two = _bool(t, "two_sided", False)
        angle = _number(t, "angle", 180.0, 0.0, 180.0, lo_open=True)
        if kind == "spot" and angle >= 180.0:
            raise SceneError("a spot light needs an angle of influence < 180 degrees, got "
                             f"{angle:g}" + ("" if "angle" in t else " (the default)"),
                             key="angle" if "angle" in t else "kind")
        if kind != "spot" and angle != 180.0:
            raise SceneError(f"an {kind} light emits over 180 degrees; a narrower angle "
                             "needs kind = \"spot\"", key="angle")
        if kind == "omni" and two:
            raise SceneError("an omni light emits everywhere: it cannot be two-sided",
                             key="two_sided")
        intensity = _number(t, "intensity", 1.0, 0.0, lo_open=True)
        color = _color(t, "color", [1, 1, 1], math.inf)
        if not (color > 0).any():
            raise SceneError("color is black: the light would emit nothing", key="color")
        try:
            light = Light(name, pos, tri, kind, two, angle, intensity, color)
        except SceneError as e:
            key = "kind" if "kind" in t and ("closed" in e.detail or "inwards" in e.detail
                                              or "net direction" in e.detail) else src
            raise SceneError(e.detail, key=key) from None
        return light, explicit
    except SceneError as e:
        raise doc.relocate(e, prefix, src) from None


def _tables(doc: _Doc, data: dict, key: str) -> list:
    v = data.get(key, [])
    if not isinstance(v, list):
        raise doc.error(f"expected [[{key}]] tables, got {type(v).__name__}", key)
    return v


def load_toml(path: str | Path) -> Scene:
    """Read the TOML scene file ``path`` (the format is in this module's docstring) and
    return its validated ``Scene``; SceneError names the file, key and line of anything
    wrong."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise SceneError(f"cannot read the scene file: {e.strerror or e}", path=path) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SceneError(f"not UTF-8 text ({e.reason} at byte {e.start})", path=path) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        m = re.search(r"line (\d+)", str(e))
        raise SceneError(f"malformed TOML: {e}", path=path,
                         line=int(m.group(1)) if m else None) from None
    doc = _Doc(path, text)
    for k in data:
        if k not in TOP_KEYS:
            raise doc.error(f"unknown key {k!r}; a scene has {list(TOP_KEYS)}", k)
    if "description" in data and not isinstance(data["description"], str):
        raise doc.error("expected a string", "description")
    try:
        up = _up(data, None)
    except SceneError as e:
        raise doc.error(e.detail, "up") from None
    camera = _camera(doc, data["camera"]) if "camera" in data else None
    objects: list[tuple[Object, bool, str]] = []
    for i, t in enumerate(_tables(doc, data, "object")):
        objs, explicit = _objects(doc, i, t, up)
        objects += [(o, explicit, f"object[{i}]") for o in objs]
    lights = []
    for i, t in enumerate(_tables(doc, data, "light")):
        light, explicit = _light(doc, i, t, up)
        lights.append((light, explicit, f"light[{i}]"))
    if not objects:
        raise SceneError("the scene has no [[object]] tables", path=path)
    if not lights:
        raise SceneError("the scene has no [[light]] tables (a scene needs at least one "
                         "light)", path=path)
    # Names given in the file must be unique; generated ones are made unique around them.
    taken: dict[str, str] = {}
    for x, explicit, where in (*objects, *lights):
        if explicit and x.name in taken and taken[x.name] != where:
            raise doc.error(f"name {x.name!r} is already used by {taken[x.name]}",
                            f"{where}.name")
        if explicit:
            taken.setdefault(x.name, where)
    everything = [x for x, _, _ in (*objects, *lights)]
    fixed = [x.name if e else None for x, e, _ in (*objects, *lights)]
    names = _fresh_names([x.name for x in everything], fixed)
    renamed = [x if x.name == n else _renamed(x, n) for x, n in zip(everything, names,
                                                                     strict=True)]
    try:
        return Scene(tuple(renamed[:len(objects)]), tuple(renamed[len(objects):]), camera,
                     path)
    except SceneError as e:
        raise e.located(path) from None


def _fresh_names(names: list[str], fixed: list[str | None]) -> list[str]:
    """Generated names made unique, avoiding the names given explicitly."""
    given = {n for n in fixed if n is not None}
    out, used = [], set(given)
    for n, f in zip(names, fixed, strict=True):
        if f is not None:
            out.append(n)
            continue
        cand = unique_names([*sorted(used), n])[-1] if n in used else n
        used.add(cand)
        out.append(cand)
    return out


def _renamed(x: Object | Light, name: str) -> Object | Light:
    if isinstance(x, Object):
        return Object(name, x.positions, x.triangles, x.normals, x.uvs, x.material, x.two_sided)
    return Light(name, x.positions, x.triangles, x.kind, x.two_sided, x.angle, x.intensity,
                 x.color)
