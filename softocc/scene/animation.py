"""Animated scenes: keyframed transforms of objects, lights and the camera in a TOML scene.

A scene file may carry ``[[animation]]`` tables, one per animated target::

    [[animation]]
    target = "box3"              # an object's or light's name, or "camera"
    interpolation = "smooth"     # "linear" (default) | "smooth" (ease in and out per key)
    pivot = [0, 0, 0]            # optional: the point rotate and scale turn about
    frames = [0, 120]            # optional: the frame range (default: first to last key)

    [[animation.key]]            # one or more keys, frames increasing
    frame = 0
    translate = [0, 0, 0]
    [[animation.key]]
    frame = 120
    translate = [3, 0, 0]
    rotate = [0, 0, 90]          # degrees about x, y, z, in that order

A key's ``translate`` [x, y, z] (world units), ``rotate`` [degrees about x, y, z] and
``scale`` (a number or [x, y, z]; not for the camera) give the target's motion *relative to
its placement in the file* (frame values are applied after the table's own ``translate``
/ ``rotate`` / ``scale``): p' = T + P + R S (p - P) with P the pivot, by default the
target's bounds centre (a light's: its centre; the camera's: its ``target``, so a rotating
camera orbits what it looks at).  A light's keys may also give ``intensity`` (> 0) and
``color`` ([r, g, b] >= 0), absolute values.  Each channel is interpolated between the
keys that give it (rotation component-wise in degrees, so [0, 0, 360] is a whole turn);
the first key gives every channel it leaves out the file's value (no motion, the light's
own intensity and color); before the first and after the last key the target holds
still.  ``"smooth"`` eases each segment with 3u^2 - 2u^3.  Frames are integers; the
scene's frame range runs from the smallest start to the largest end.

``load_animated(path)`` reads such a file (an unanimated file gives an animation of one
frame); ``scene_at(animated, frame)`` is the ``Scene`` at a frame, ``frames(animated,
range)`` a generator of them.  Errors are ``SceneError``s naming the file, the key
(``animation[1].key[0].rotate``) and its line.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..geometry import compose
from .model import Camera, Light, Object, Scene, SceneError
from .primitives import Geometry, apply_transform
from .toml import _Doc, _is_num, load_toml

INTERPOLATIONS = ("linear", "smooth")
TRACK_KEYS = ("target", "interpolation", "pivot", "frames", "key")
KEY_KEYS = ("frame", "translate", "rotate", "scale", "intensity", "color")
CAMERA = "camera"


@dataclass(frozen=True)
class Key:
    """One keyframe: ``frame`` and the channels it sets (None: not set by this key)."""

    frame: int
    translate: np.ndarray | None = None
    rotate: np.ndarray | None = None
    scale: np.ndarray | None = None
    intensity: float | None = None
    color: np.ndarray | None = None


@dataclass(frozen=True)
class Track:
    """The keys of one target (an object's or light's name, or "camera"); ``kind`` is
    "object", "light" or "camera"; ``pivot`` (3,) world point; ``frames`` (first, last)."""

    target: str
    kind: str
    keys: tuple[Key, ...]
    pivot: np.ndarray
    interpolation: str
    frames: tuple[int, int]

    def value(self, channel: str, frame: float) -> np.ndarray | float | None:
        """The channel interpolated at ``frame``; None when no key sets it."""
        keys = [k for k in self.keys if getattr(k, channel) is not None]
        if not keys:
            return None
        if frame <= keys[0].frame:
            return getattr(keys[0], channel)
        if frame >= keys[-1].frame:
            return getattr(keys[-1], channel)
        j = next(i for i, k in enumerate(keys) if k.frame > frame)
        a, b = keys[j - 1], keys[j]
        u = (frame - a.frame) / (b.frame - a.frame)
        if self.interpolation == "smooth":
            u = u * u * (3.0 - 2.0 * u)
        va, vb = getattr(a, channel), getattr(b, channel)
        return va + (vb - va) * u

    def matrix(self, frame: float) -> np.ndarray | None:
        """The (4, 4) motion at ``frame`` (column vectors), or None where it is the
        identity (the target is then the file's, bit for bit)."""
        t, r, s = (self.value(c, frame) for c in ("translate", "rotate", "scale"))
        if all(v is None or np.array_equal(v, ident) for v, ident in
               ((t, np.zeros(3)), (r, np.zeros(3)), (s, np.ones(3)))):
            return None
        about = compose(None, r, s)  # R S about the origin, then moved to turn about P
        about[:3, 3] = self.pivot - about[:3, :3] @ self.pivot
        if t is not None:
            about[:3, 3] += t
        return about


@dataclass(frozen=True)
class AnimatedScene:
    """A scene and its tracks.  ``base``: the scene as the file places it; ``tracks``: one
    per animated target; ``frame_range`` (first, last): integer frames, inclusive."""

    base: Scene
    tracks: tuple[Track, ...]
    frame_range: tuple[int, int]

    def at(self, frame: float) -> Scene:
        """The scene at ``frame`` (``scene_at``)."""
        return scene_at(self, frame)


def scene_at(animated: AnimatedScene, frame: float) -> Scene:
    """The ``Scene`` at ``frame``: every track applied to the file's scene.  Targets
    that do not move at ``frame`` are the file's objects themselves (the same arrays), so
    frame-to-frame comparisons see them unchanged."""
    if isinstance(frame, bool) or not _is_num(frame) or not math.isfinite(frame):
        raise ValueError(f"frame must be a finite number, got {frame!r}")
    base = animated.base
    by_target = {t.target: t for t in animated.tracks}
    try:
        objects = tuple(_moved_object(o, by_target[o.name], frame) if o.name in by_target
                        else o for o in base.objects)
        lights = tuple(_moved_light(lt, by_target[lt.name], frame) if lt.name in by_target
                       else lt for lt in base.lights)
        camera = base.camera
        if camera is not None and CAMERA in by_target:
            camera = _moved_camera(camera, by_target[CAMERA], frame)
    except SceneError as e:
        raise SceneError(f"at frame {frame:g}: {e.detail}", path=base.source,
                         key=e.key) from None
    return Scene(objects, lights, camera, base.source, base.up, base.notes)


def frames(animated: AnimatedScene, which: Iterable[int] | None = None) -> Iterator[Scene]:
    """The scenes at the frames ``which`` (default: every frame of ``frame_range``)."""
    first, last = animated.frame_range
    for f in range(first, last + 1) if which is None else which:
        yield scene_at(animated, f)


def _moved_object(o: Object, track: Track, frame: float) -> Object:
    m = track.matrix(frame)
    if m is None:
        return o
    g = apply_transform(Geometry(o.positions, o.triangles, o.normals, o.uvs), m)
    return Object(o.name, g.positions, g.triangles, g.normals, g.uvs, o.material,
                  o.two_sided)


def _moved_light(lt: Light, track: Track, frame: float) -> Light:
    m = track.matrix(frame)
    pos, tri = lt.positions, lt.triangles
    if m is not None:
        g = apply_transform(Geometry(pos, tri, np.zeros_like(pos), None), m)
        pos, tri = g.positions, g.triangles
    intensity = track.value("intensity", frame)
    color = track.value("color", frame)
    if m is None and intensity is None and color is None:
        return lt
    return Light(lt.name, pos, tri, lt.kind, lt.two_sided, lt.angle,
                 lt.intensity if intensity is None else float(intensity),
                 lt.color if color is None else color)


def _moved_camera(c: Camera, track: Track, frame: float) -> Camera:
    m = track.matrix(frame)
    if m is None:
        return c
    eye = m[:3, :3] @ c.eye + m[:3, 3]
    target = m[:3, :3] @ c.target + m[:3, 3]
    return Camera(eye, target, m[:3, :3] @ c.up, c.fov_y, c.near, c.far, c.size)


# ---------------------------------------------------------------------------------------
# Reading.


def load_animated(path: str | Path) -> AnimatedScene:
    """Read the TOML scene file ``path`` with its ``[[animation]]`` tables (this module's
    docstring has the format); SceneError names the file, key and line of anything
    wrong."""
    path = Path(path)
    base = load_toml(path)  # checks everything but the animation (and that the file parses)
    text = path.read_text(encoding="utf-8")
    tables = tomllib.loads(text).get("animation", [])
    doc = _Doc(path, text)
    _key_lines(doc, tables)
    if not isinstance(tables, list):
        raise doc.error("expected [[animation]] tables", "animation")
    names = {o.name: "object" for o in base.objects} | {lt.name: "light" for lt in base.lights}
    tracks: list[Track] = []
    for i, t in enumerate(tables):
        track = _track(doc, i, t, base, names)
        if any(x.target == track.target for x in tracks):
            raise doc.error(f"{track.target!r} is animated twice (give it one table)",
                            f"animation[{i}].target")
        tracks.append(track)
    if tracks:
        span = (min(t.frames[0] for t in tracks), max(t.frames[1] for t in tracks))
    else:
        span = (0, 0)
    return AnimatedScene(base, tuple(tracks), span)


def _key_lines(doc: _Doc, tables: object) -> None:
    """The scanner numbers ``[[animation.key]]`` tables across the whole file
    (``animation.key[j]``); errors name them per animation (``animation[i].key[k]``)."""
    if not isinstance(tables, list):
        return
    j = 0
    for i, t in enumerate(tables):
        keys = t.get("key", []) if isinstance(t, dict) else []
        for k in range(len(keys) if isinstance(keys, list) else 0):
            old, new = f"animation.key[{j}]", f"animation[{i}].key[{k}]"
            for name, line in list(doc.lines.items()):
                if name == old or name.startswith(old + "."):
                    doc.lines[new + name[len(old):]] = line
            j += 1


def _table(doc: _Doc, prefix: str, t: object, keys: tuple[str, ...]) -> None:
    """Raise the file's error unless ``t`` is a table whose keys are all in ``keys``."""
    if not isinstance(t, dict):
        raise doc.error(f"expected a table, got {t!r}", prefix)
    for k in t:
        if k not in keys:
            raise doc.error(f"unknown key {k!r}; expected one of {sorted(keys)}",
                            f"{prefix}.{k}")


def _track(doc: _Doc, i: int, t: object, base: Scene, names: dict[str, str]) -> Track:
    prefix = f"animation[{i}]"
    _table(doc, prefix, t, TRACK_KEYS)
    target = t.get("target")
    if not isinstance(target, str):
        raise doc.error("needs target = \"name\" (an object, a light or \"camera\")", prefix)
    if target == CAMERA:
        if base.camera is None:
            raise doc.error("the scene has no [camera] to animate", f"{prefix}.target")
        kind = CAMERA
    elif target in names:
        kind = names[target]
    else:
        raise doc.error(f"no object or light is named {target!r}; expected \"camera\" or one "
                        f"of {sorted(names)}", f"{prefix}.target")
    interpolation = t.get("interpolation", "linear")
    if interpolation not in INTERPOLATIONS:
        raise doc.error(f"expected one of {list(INTERPOLATIONS)}, got {interpolation!r}",
                        f"{prefix}.interpolation")
    raw_keys = t.get("key")
    if not isinstance(raw_keys, list) or not raw_keys:
        raise doc.error("needs one or more [[animation.key]] tables", prefix)
    keys = tuple(_key(doc, f"{prefix}.key[{k}]", kt, kind) for k, kt in enumerate(raw_keys))
    for k in range(1, len(keys)):
        if keys[k].frame <= keys[k - 1].frame:
            raise doc.error(f"frames must increase from key to key, got {keys[k].frame} "
                            f"after {keys[k - 1].frame}", f"{prefix}.key[{k}].frame")
    # The first key starts from the file's placement in every channel it leaves out.
    rest = {"translate": np.zeros(3), "rotate": np.zeros(3), "scale": np.ones(3)}
    if kind == "light":
        lt = next(x for x in base.lights if x.name == target)
        rest |= {"intensity": float(lt.intensity), "color": np.asarray(lt.color, float)}
    first = {c: v for c, v in rest.items() if getattr(keys[0], c) is None}
    if kind == CAMERA:
        first.pop("scale", None)
    keys = (replace(keys[0], **first), *keys[1:])
    span = (keys[0].frame, keys[-1].frame)
    if "frames" in t:
        v = t["frames"]
        if not (isinstance(v, list) and len(v) == 2 and all(
                isinstance(x, int) and not isinstance(x, bool) for x in v) and v[0] <= v[1]):
            raise doc.error(f"expected [first, last] integer frames, first <= last, got {v!r}",
                            f"{prefix}.frames")
        if not v[0] <= span[0] <= span[1] <= v[1]:
            raise doc.error(f"the keys' frames {span[0]}..{span[1]} lie outside {v}",
                            f"{prefix}.frames")
        span = (v[0], v[1])
    if "pivot" in t:
        pivot = _vec(doc, t, "pivot", prefix)
    elif kind == CAMERA:
        pivot = np.asarray(base.camera.target, dtype=np.float64)
    else:
        item = next(x for x in (*base.objects, *base.lights) if x.name == target)
        pivot = (np.asarray(item.center, dtype=np.float64) if kind == "light"
                 else np.asarray(item.bounds, dtype=np.float64).mean(axis=0))
    return Track(target, kind, keys, pivot, interpolation, span)


def _vec(doc: _Doc, t: dict, key: str, prefix: str) -> np.ndarray:
    v = t[key]
    if not (isinstance(v, list) and len(v) == 3
            and all(_is_num(x) and math.isfinite(x) for x in v)):
        raise doc.error(f"expected 3 numbers, got {v!r}", f"{prefix}.{key}")
    return np.array(v, dtype=np.float64)


def _key(doc: _Doc, prefix: str, t: object, kind: str) -> Key:
    _table(doc, prefix, t, KEY_KEYS)
    frame = t.get("frame")
    if isinstance(frame, bool) or not isinstance(frame, int):
        raise doc.error(f"needs frame = an integer, got {frame!r}",
                        f"{prefix}.frame" if "frame" in t else prefix)
    if kind != "light":
        for k in ("intensity", "color"):
            if k in t:
                raise doc.error(f"{k} applies to lights; the target is a {kind}",
                                f"{prefix}.{k}")
    if kind == CAMERA and "scale" in t:
        raise doc.error("a camera cannot be scaled (translate and rotate it)", f"{prefix}.scale")
    translate = _vec(doc, t, "translate", prefix) if "translate" in t else None
    rotate = _vec(doc, t, "rotate", prefix) if "rotate" in t else None
    scale = None
    if "scale" in t:
        s = t["scale"]
        scale = np.full(3, float(s)) if _is_num(s) and math.isfinite(s) \
            else _vec(doc, t, "scale", prefix)
        if (scale == 0).any():
            raise doc.error(f"scale must not be zero, got {s!r}", f"{prefix}.scale")
    intensity = None
    if "intensity" in t:
        v = t["intensity"]
        if not (_is_num(v) and math.isfinite(v) and v > 0):
            raise doc.error(f"expected a number > 0, got {v!r}", f"{prefix}.intensity")
        intensity = float(v)
    color = None
    if "color" in t:
        color = _vec(doc, t, "color", prefix)
        if (color < 0).any() or not (color > 0).any():
            raise doc.error(f"components must be >= 0 and not all 0, got {color.tolist()}",
                            f"{prefix}.color")
    return Key(frame, translate, rotate, scale, intensity, color)
