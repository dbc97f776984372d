"""The demo job: an occluder in front of a light quad, one occlusion query, a PNG of the
fragments that passed (white) over the occluder's depth (grey)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import create_context
from .geometry import perspective


def run_demo(out: str | Path = "demo.png", size: int = 256) -> dict:
    """Draw a square occluder into depth, count the fragments of a light quad behind it
    with a ``samples_passed`` query (``record=True``), write the picture to ``out``;
    returns {"passed", "unoccluded", "visibility", "png"}."""
    from skimage.io import imsave

    ctx = create_context(size, size)
    proj = perspective(np.tan(np.radians(60.0) / 2), 0.1, 20.0)
    view = np.eye(4)
    view[2, 3] = -4.0  # camera 4 units in front of the origin
    mvp = (proj @ view).astype(np.float32)
    quad = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float32)
    tris = np.array([[0, 1, 2], [0, 2, 3]])
    light = ctx.mesh(quad * [1.5, 1.5, 1] + [0, 0, -2], tris, name="light")
    occluder = ctx.mesh(quad * [0.8, 0.6, 1] + [-0.3, 0.2, 0], tris, name="occluder")

    ctx.depth_test = True
    ctx.clear(depth=1.0)
    ctx.color_mask = (False, False, False, False)
    ctx.draw(occluder, mvp=mvp)
    ctx.depth_mask = False
    unoccluded = ctx.query()
    q = ctx.query("samples_passed", record=True)
    with q:
        ctx.draw(light, mvp=mvp)
    ctx.depth_test = False
    with unoccluded:
        ctx.draw(light, mvp=mvp)

    depth = ctx.read_depth()
    img = np.where(depth < 1.0, 96, 16).astype(np.uint8)
    img[q.fragments > 0] = 255
    png = Path(out)
    imsave(png, img[::-1], check_contrast=False)  # row 0 is the bottom in GL
    return {
        "passed": q.result,
        "unoccluded": unoccluded.result,
        "visibility": q.result / unoccluded.result,
        "png": str(png),
    }
