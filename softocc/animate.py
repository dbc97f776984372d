"""Frame after frame: ``Animator`` / ``sample_frames`` sample an animated scene, keeping the
previous frame's state and redoing only what a change can reach.

Every frame's result equals a fresh ``sample(scene_at(animated, f), **options)`` array for
array.  Per frame, in order: a scene identical to the previous frame's (a hold) keeps its
result outright (``sample`` is deterministic); otherwise, where ``sample``'s low-level
``reuse=`` applies (``method="hq"``, a fixed resolution, ``occluders="all"``), the new
frame is sampled with ``reuse=(previous scene, previous result)``: pairs whose vertex, light
mesh and query frustum nothing changed keep their counts (a light's intensity or colour
change needs no query at all); everything else -- the camera or a light moving, the
scene's bounds changing, the other methods and ``resolution="auto"`` -- is sampled in full,
and ``Frame.how`` says why.
"""

from __future__ import annotations

import pickle
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .result import SampleResult
from .sampling import _same_mesh, sample
from .scene.animation import AnimatedScene, scene_at
from .scene.model import Camera, Scene

STATE_VERSION = 1


@dataclass
class Frame:
    """One sampled frame.  ``reused`` / ``recomputed``: query jobs (hq: (vertex, light)
    pairs) kept from the previous frame / run; ``seconds``: wall time of the frame
    (the scene's construction included); ``how``: "unchanged", "incremental" or
    "full (<why>)"."""

    frame: int
    scene: Scene
    result: SampleResult
    reused: int
    recomputed: int
    seconds: float
    how: str


class Animator:
    """Samples the frames of ``animated`` one after the other with ``sample``'s keyword
    ``options`` (every one but ``reuse``), reusing the previous frame's state where that
    provably changes nothing (the module docstring)."""

    def __init__(self, animated: AnimatedScene, **options: object) -> None:
        if "reuse" in options:
            raise ValueError("Animator keeps the previous frame itself: do not pass reuse")
        self.animated, self.options = animated, options
        self.previous: tuple[Scene, SampleResult] | None = None
        self.last_frame: int | None = None
        # sample's reuse= needs these (its defaults: hq, R 32, occluders "all").
        self.can_reuse = (options.get("method", "hq") == "hq"
                          and options.get("resolution", 32) != "auto"
                          and options.get("occluders", "all") == "all")

    def step(self, frame: int) -> Frame:
        """Sample ``frame`` (any frame; the nearer to the previous one, the more is kept)."""
        t = time.perf_counter()
        scene = scene_at(self.animated, frame)
        prev = self.previous
        if prev is not None and _identical(prev[0], scene):
            result, how = prev[1], "unchanged"
            st = result.stats["5-7 per vertex"]
            reused, recomputed = st["jobs"] + st.get("reused", 0), 0
        else:
            why = self._full_because(scene)
            reuse = None if why else prev
            result = sample(scene, reuse=reuse, **self.options)  # type: ignore[arg-type]
            st = result.stats["5-7 per vertex"]
            reused, recomputed = st.get("reused", 0), st["jobs"]
            how = f"full ({why})" if why else "incremental"
        self.previous, self.last_frame = (scene, result), frame
        return Frame(frame, scene, result, reused, recomputed, time.perf_counter() - t, how)

    def run(self, which: Iterable[int] | None = None) -> Iterator[Frame]:
        """``step`` each frame of ``which`` in turn (default: the whole frame range)."""
        first, last = self.animated.frame_range
        for f in range(first, last + 1) if which is None else which:
            yield self.step(f)

    def _full_because(self, scene: Scene) -> str:
        """Why the next frame cannot reuse the previous one ("" when it can)."""
        if self.previous is None:
            return "first frame"
        if not self.can_reuse:
            return "reuse needs method hq, a fixed resolution and occluders all"
        old = self.previous[0]
        if not _same_camera(old.camera, scene.camera):
            return "the camera moved"
        if len(old.lights) != len(scene.lights) or not all(
                _same_mesh(a, b) for a, b in zip(old.lights, scene.lights, strict=True)):
            return "a light moved"
        if not np.array_equal(old.bounds, scene.bounds):
            return "the scene's bounds changed"
        return ""

    def save(self, path: str | Path) -> Path:
        """Write the state (the last frame, its scene and result, the options) to ``path``
        (a pickle) to ``resume`` a long bake later; returns the path."""
        if self.previous is None:
            raise ValueError("nothing to save: no frame has been sampled yet")
        path = Path(path)
        with path.open("wb") as f:
            pickle.dump({"version": STATE_VERSION, "options": self.options,
                         "frame": self.last_frame, "scene": self.previous[0],
                         "result": self.previous[1]}, f)
        return path

    @classmethod
    def resume(cls, path: str | Path, animated: AnimatedScene, **options: object) -> Animator:
        """An Animator of ``animated`` that goes on from the state ``save`` wrote to
        ``path``; ``options`` must be the saved ones (ValueError otherwise).  Only load
        files you wrote: a pickle can run code."""
        with Path(path).open("rb") as f:
            state = pickle.load(f)  # noqa: S301 - the caller's own state file
        if not isinstance(state, dict) or state.get("version") != STATE_VERSION:
            raise ValueError(f"{path}: not a softocc animation state (version "
                             f"{STATE_VERSION})")
        if state["options"] != options:
            raise ValueError(f"{path}: saved with options {state['options']}, not {options}")
        a = cls(animated, **options)
        a.previous, a.last_frame = (state["scene"], state["result"]), state["frame"]
        return a


def sample_frames(animated: AnimatedScene, which: Iterable[int] | None = None,
                  **options: object) -> Iterator[Frame]:
    """Each frame of ``which`` (default: the whole frame range) of ``animated``, sampled
    with ``sample``'s keyword ``options`` and the previous frame's state (``Animator``)."""
    return Animator(animated, **options).run(which)


def _same_camera(a: Camera | None, b: Camera | None) -> bool:
    if a is None or b is None:
        return a is b
    return all(np.array_equal(np.asarray(getattr(a, f)), np.asarray(getattr(b, f)))
               for f in ("eye", "target", "up", "fov_y", "near", "far", "size"))


def _same_array(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    """Both None, or equal arrays."""
    return a is b or (a is not None and b is not None and np.array_equal(a, b))


def _identical(a: Scene, b: Scene) -> bool:
    """Whether ``sample`` sees the same input in both scenes (materials aside: they only
    shade)."""
    if len(a.objects) != len(b.objects) or len(a.lights) != len(b.lights):
        return False
    objects = all(x is y or (_same_mesh(x, y) and _same_array(x.normals, y.normals)
                             and x.two_sided == y.two_sided)
                  for x, y in zip(a.objects, b.objects, strict=True))
    lights = all(x is y or (_same_mesh(x, y) and (x.kind, x.two_sided, x.angle, x.intensity)
                            == (y.kind, y.two_sided, y.angle, y.intensity)
                            and np.array_equal(x.color, y.color))
                 for x, y in zip(a.lights, b.lights, strict=True))
    return objects and lights and _same_camera(a.camera, b.camera)
