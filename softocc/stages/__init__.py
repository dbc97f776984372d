"""The seed's staged per-vertex area-light visibility algorithm, one module per stage.

1 ``view_cull`` (perspective): object bounds against the camera frustum.
2 ``view_occlusion`` (perspective): bounding-box proxies queried against the camera depth.
3 ``light_cull``: object bounds against the frusta of spot and 2D lights.
4 ``backface`` (perspective): faces whose plane has the camera behind them.
5-7 ``vertex``: per unique vertex, per light: plane tests, a frustum fitted around the
  light, occluders culled against it, and occlusion queries (hq, lq, lq5).
The geometry they share is in ``softocc.geometry``.
"""
