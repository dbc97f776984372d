"""``softocc.scene``: scenes to sample — objects, lights and an optional camera.

``load(path, **options)`` reads a scene: a ``.toml`` scene file (``load_toml``; the format
is in ``softocc.scene.toml``) or a single model file — ``.3ds`` or anything trimesh
loads — whose emissive or name-matched objects are its lights, with a default light when
it has none (``load_model_scene``); ``from_trimesh`` makes one of a trimesh mesh or
scene in memory.
Everything returned is validated (``softocc.scene.model``); bad input raises
``SceneError`` (a ``ValueError``) whose message names the file and the place in it.
"""

from __future__ import annotations

from pathlib import Path

from .loaders import load_mesh_file
from .model import LIGHT_KINDS, Camera, Light, Material, Object, Scene, SceneError
from .model_scene import from_trimesh, load_model_scene
from .primitives import PRIMITIVES
from .tds import parse_3ds, read_3ds
from .toml import load_toml

__all__ = [
    "LIGHT_KINDS",
    "PRIMITIVES",
    "Camera",
    "Light",
    "Material",
    "Object",
    "Scene",
    "SceneError",
    "from_trimesh",
    "load",
    "load_mesh_file",
    "load_model_scene",
    "load_toml",
    "parse_3ds",
    "read_3ds",
]


def load(path: str | Path, **options: object) -> Scene:
    """The scene in ``path``: ``.toml`` -> ``load_toml(path)``; any other suffix ->
    ``load_model_scene(path, **options)`` (``up``, and ``model_scene``'s keywords:
    ``light_pattern``, ``light_kind``, ``light_angle``, ``light_intensity``,
    ``two_sided_lights``, ``default_light``, ``floor``, ``use_camera``,
    ``default_camera``, ``camera_size``).  Options left at None are ignored for TOML
    scenes; others are an error there."""
    path = Path(path)
    if path.suffix.lower() == ".toml":
        given = sorted(k for k, v in options.items() if v is not None)
        if given:
            raise SceneError(f"options {given} apply to model files, not TOML scenes (set "
                             "them in the scene file)", path=path)
        return load_toml(path)
    return load_model_scene(path, **options)  # type: ignore[arg-type]
