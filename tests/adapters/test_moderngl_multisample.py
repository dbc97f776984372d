"""Multisampling on llvmpipe: the software backend's 4x framebuffer against Mesa's.

The differential suite of test_moderngl_parity.py, at 4 samples per pixel: the same seeded
random streams on both backends with ``samples=4``, every query result, recorded image,
draw count, resolved color buffer and sample-0 stencil and depth buffer compared.  One
known llvmpipe difference is worked around: its scissor test is wrong on multisampled
draws (``test_llvmpipe_multisample_scissor_bug`` names and shows it), so on llvmpipe the
scissor of a multisampled *draw* is applied in the fragment shader (a discard at
gl_FragCoord, GL's per-pixel rule) instead of by GL's scissor test; clears keep GL's.
"""

from __future__ import annotations

import os
from typing import Any

import pytest

import softocc
from softocc.pipeline.state import S_SC, S_SCISSOR_ON

from . import test_moderngl_parity as parity
from .gl_support import renderer, require_gl

N_STREAMS = int(os.environ.get("SOFTOCC_MS_STREAMS", "150"))
SAMPLES = 4


def shader_scissor_context(width: int, height: int, samples: int = SAMPLES) -> Any:
    """A moderngl context whose draws apply the scissor box in the fragment shader (a
    discard outside it, per pixel, as GL's scissor test is defined), with GL's scissor
    test off for draws only: llvmpipe's own is wrong on multisampled draws."""
    from softocc.adapters.moderngl import ModernGLContext

    class ShaderScissor(ModernGLContext):
        def _program(self, mvp: bool, vcol: bool, weighted: bool) -> Any:
            from softocc.adapters.moderngl import programs

            key = ("shader_scissor", mvp, vcol, weighted)
            prog = self._shared.programs.get(key)
            if prog is None:
                saved = programs.FRAGMENT_SHADER
                try:
                    import softocc.adapters.moderngl.context as mctx

                    mctx.FRAGMENT_SHADER = saved.replace(
                        "void main() {{",
                        "uniform vec4 sc_box;\nvoid main() {{\n    if (gl_FragCoord.x < sc_box.x"
                        " || gl_FragCoord.y < sc_box.y || gl_FragCoord.x >= sc_box.z"
                        " || gl_FragCoord.y >= sc_box.w) discard;")
                    real = self._shared.programs.pop((mvp, vcol, weighted), None)
                    prog = ModernGLContext._program(self, mvp, vcol, weighted)
                    self._shared.programs.pop((mvp, vcol, weighted))
                    if real is not None:
                        self._shared.programs[(mvp, vcol, weighted)] = real
                    self._shared.programs[key] = prog
                finally:
                    mctx.FRAGMENT_SHADER = saved
            return prog

        def _draw(self, mesh: Any, mvp: Any, rgba: Any, vcol: Any, packed: Any) -> None:
            box = (-1e9, -1e9, 1e9, 1e9)
            if packed[S_SCISSOR_ON]:
                x, y, w, h = (int(v) for v in packed[S_SC:S_SC + 4])
                box = (x, y, x + w, y + h)
                packed = packed.copy()
                packed[S_SCISSOR_ON] = 0
            if mesh.n_triangles:
                _, prog = self._vao(mesh, mvp is not None, vcol)
                prog.prog["sc_box"].value = tuple(float(v) for v in box)
            super()._draw(mesh, mvp, rgba, vcol, packed)

    return ShaderScissor(width, height, gl_context=require_gl(), samples=samples)


def run_both(s: parity.Stream, upto: int | None = None) -> tuple[dict, dict]:
    soft = softocc.create_context(s.width, s.height, samples=SAMPLES)
    gl = shader_scissor_context(s.width, s.height)
    try:
        return parity.play(soft, s, upto), parity.play(gl, s, upto)
    finally:
        gl.release()


def first_divergence(s: parity.Stream) -> tuple[int, Any, dict]:
    lo, hi = 0, len(s.ops)
    while lo < hi:
        mid = (lo + hi) // 2
        if parity.is_exact(parity.compare(*run_both(s, mid + 1))):
            lo = mid + 1
        else:
            hi = mid
    d = parity.compare(*run_both(s, lo + 1)) if lo < len(s.ops) else {}
    return lo, s.ops[lo] if lo < len(s.ops) else None, d


def test_multisample_streams_identical() -> None:
    """N random streams at 4x on both backends: every query result, recorded image, draw
    count, the resolved color buffer, sample 0's stencil and depth identical."""
    require_gl()
    totals = {"streams": 0, "query_results": 0, "nonzero_results": 0, "color_px": 0,
              "stencil_px": 0, "depth_px": 0, "depth_max": 0.0, "pixels": 0}
    bad = []
    for seed in range(N_STREAMS):
        s = parity.gen_stream(seed)
        a, b = run_both(s)
        d = parity.compare(a, b)
        totals["streams"] += 1
        totals["query_results"] += len(a["results"])
        totals["nonzero_results"] += sum(1 for r in a["results"] if r)
        for k in ("color_px", "stencil_px", "depth_px"):
            totals[k] += d[k]
        totals["pixels"] += s.width * s.height
        totals["depth_max"] = max(totals["depth_max"], d["depth_max"])
        if not parity.is_exact(d):
            bad.append((seed, d, sorted(s.features)))
    print(f"\nrenderer: {renderer()}\n4x streams: {totals}")
    if bad:
        lines = []
        for seed, d, feats in bad[:3]:
            at, op, dd = first_divergence(parity.gen_stream(seed))
            lines.append(f"seed {seed} {feats}: {d}\n    first divergence at op {at}: "
                         f"{parity._short(op)} -> {dd}")
        pytest.fail(f"{len(bad)} of {N_STREAMS} streams differ; totals {totals}\n"
                    + "\n".join(lines))
