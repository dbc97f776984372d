"""``SampleResult``: what ``softocc.sample`` returns, per receiver vertex and light, and its
``.npz`` layout."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class SampleResult:
    """Per-vertex results.  V = unique receiver vertices considered (position and normal),
    L = lights (one combined column for ``lq``).

    ``counts`` / ``unoccluded`` (V, L) int64: light fragments that passed with occluders /
    without them (none of a light's part below the receiver's plane), at
    ``pair_resolution`` (V, L) (the R x R viewport of each pair's query, 0 where none ran);
    ``visibility`` = counts / unoccluded (0 where nothing was counted): the fraction of the
    light's *image-plane footprint* that is unoccluded, which weighs each piece of the
    light by its projected size in the query frustum (not the area-uniform visibility, not
    irradiance) -- except for ``lq``, whose visibility is always weighted / weighted_unoccluded
    (its 170-degree view gives a pixel at its rim ~1/cos^3 less solid angle than one on
    its axis, so counts would let a sliver of light near the horizon outweigh a light
    overhead); ``unshadowed`` (V, L, 3): Lambert's analytic
    unshadowed irradiance of the light's polygons (radiance x color), in the scene's
    radiance units times steradians; ``irradiance`` (V, L, 3), same units, estimates the
    physical (shadowed) irradiance: with ``estimator="ratio"`` unshadowed x visibility
    (biased where the footprint weighting differs from cos / r^2), with ``"weighted"``
    radiance x color x ``weighted``, where ``weighted`` / ``weighted_unoccluded`` (V, L)
    are the weighted queries' sums of pixel solid angle x receiver cosine over the
    visible / all light pixels (steradians; None for "ratio" but with ``lq``; ``lq``'s
    lights share its one pair of sums, as if of one radiance), which converge to the
    physical values as R grows; with ``"weighted_ratio"`` unshadowed x weighted /
    weighted_unoccluded (the analytic light, the weighted queries' shadow fraction: no
    footprint bias, and the light's own pixel quantisation cancels).  ``known`` (V, L)
    bool marks pairs decided without drawing (``resolution="auto"``: no occluder in the
    frustum, visibility 1, counts 0).  ``object_vertices[k]`` maps object k's vertices to rows;
    ``culled_by[k]`` is the stage (1, 2 or 3) that removed object k, 0 if kept.
    After global illumination (``GIResult.sample_result``) ``irradiance`` is the total as
    one column and ``direct`` / ``indirect`` (V, 3) keep its two parts (same units; None
    otherwise).
    """

    positions: np.ndarray
    normals: np.ndarray
    sampled: np.ndarray
    counts: np.ndarray
    unoccluded: np.ndarray
    visibility: np.ndarray
    irradiance: np.ndarray
    unshadowed: np.ndarray
    light_names: list[str]
    method: str
    resolution: int | str
    mode: str
    object_vertices: list[np.ndarray]
    culled_by: np.ndarray
    stats: dict = field(default_factory=dict)
    estimator: str = "ratio"
    pair_resolution: np.ndarray | None = None
    weighted: np.ndarray | None = None
    weighted_unoccluded: np.ndarray | None = None
    known: np.ndarray | None = None
    direct: np.ndarray | None = None
    indirect: np.ndarray | None = None

    def save_npz(self, path: str | Path, scene=None) -> Path:  # noqa: ANN001 - Scene
        """Write the result to ``path`` (.npz; the name is used as given) and return it.

        Keys: each per-row array of ``ROW_ARRAYS`` the result has (V rows: the unique
        receiver vertices), ``light_names`` (L,), the strings ``method``, ``estimator``,
        ``resolution``, ``mode``, ``backend`` and ``version`` (softocc's), and ``stats``
        (the per-stage stats as JSON text).  With ``scene`` (the scene that was sampled)
        also the data per object, in the model's own vertex order: ``object_names`` (K,)
        and, for the object named n, ``objects/n/positions`` (N_k, 3) and
        ``objects/n/normals`` (N_k, 3) (the scene object's, world units, in the source
        model's own axes: ``up`` says which axis is up there), ``objects/n/faces``
        (M_k, 3) int32 indices into them, ``objects/n/rows`` (N_k,) each vertex's result
        row, and ``objects/n/<a>`` = ``<a>[rows]`` for every other per-row array a:
        ``irradiance`` (N_k, L, 3) linear, ``visibility`` (N_k, L), ``counts``,
        ``unoccluded``, ``unshadowed``, ``sampled``, ``known``, ``pair_resolution``... """
        from . import __version__

        arrays = {k: getattr(self, k) for k in ROW_ARRAYS if getattr(self, k) is not None}
        meta = {"light_names": np.array(self.light_names), "method": np.array(self.method),
                "estimator": np.array(self.estimator),
                "resolution": np.array(str(self.resolution)), "mode": np.array(self.mode),
                "backend": np.array(self.stats.get("5-7 per vertex", {}).get("backend", "")),
                "version": np.array(__version__),
                "stats": np.array(json.dumps(self.stats, default=_jsonable))}
        if scene is not None:
            meta.update(self._per_object(scene, arrays))
        path = Path(path)
        with path.open("wb") as f:  # a file object: numpy appends no ".npz" to the name
            np.savez_compressed(f, **arrays, **meta)
        return path

    def _per_object(self, scene, arrays: dict) -> dict:  # noqa: ANN001 - Scene
        """The ``objects/<name>/...`` arrays of ``save_npz``."""
        objects = list(scene.objects)
        if [len(o.positions) for o in objects] != [len(v) for v in self.object_vertices]:
            raise ValueError("save_npz: the scene's objects are not the ones this result "
                             "was sampled from (object or vertex counts differ)")
        from .scene.loaders import Y_UP

        # Row vectors: world = model @ R.T, so model = world @ R (a y-up model's rotation).
        axes = Y_UP[:3, :3] if scene.up == "y" else np.eye(3)
        out = {"object_names": np.array([o.name for o in objects]), "up": np.array(scene.up)}
        for o, rows in zip(objects, self.object_vertices, strict=True):
            key = f"objects/{o.name}/"
            out |= {key + "positions": np.asarray(o.positions) @ axes,
                    key + "normals": np.asarray(o.normals) @ axes,
                    key + "faces": np.asarray(o.triangles), key + "rows": rows}
            out |= {key + k: a[rows] for k, a in arrays.items()
                    if k not in ("positions", "normals")}
        return out


# The per-vertex arrays of a SampleResult, one row per unique receiver vertex.
ROW_ARRAYS = ("positions", "normals", "sampled", "counts", "unoccluded", "visibility",
              "irradiance", "unshadowed", "pair_resolution", "known", "weighted",
              "weighted_unoccluded", "direct", "indirect")


def _jsonable(x: object) -> object:
    # numpy scalars in the stats (counts, flags) as Python numbers.
    return x.item() if isinstance(x, np.generic) else str(x)
