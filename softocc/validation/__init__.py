"""The stability suite: where each method of ``softocc.sample`` fails, and what it does there
(``python tools/stability.py`` runs it and writes the report).

``scenes``: the small programmatic scenes and the independent truths; ``sweeps``: the
sweeps and their cases; ``runs``: the method configurations, running a sweep and its
metrics.

Each sweep moves one thing through a place where some method breaks, with small
programmatic scenes (global mode), and compares every method configuration (``CONFIGS``:
dicts of ``sample()`` keyword arguments with a label) against an independent truth:
Lambert's analytic formula for an unoccluded polygon light, the exact irradiance of a
rectangular light partly hidden by rectangles parallel to it (the visible part is the
light minus the occluders' projections from the receiver, each a rectangle), or the
Embree shadow-ray reference (``softocc.reference``, its standard error reported).

Per sweep point the receivers are a small patch of K probe vertices (a grid a few pixels
wide, so that the probes fall differently on the query's pixels).  For each method:

- ``error``: mean over the probes of |E - E_true| / E_norm, with E_norm = the probe's
  analytic unshadowed irradiance (so the error reads as a visibility error; 1 = the
  whole light lost), floored at 1e-6 of the sweep's peak unshadowed irradiance;
- ``jitter``: the standard deviation over the probes of (E - E_true) / E_norm: how much
  the answer jumps between neighbouring vertices that should agree;
- ``missed``: the fraction of lit probes whose query counted no light fragment at all
  (unoccluded = 0, so E = 0); ``skips``: lit probes the light tests of stages 5-7 drop
  (the light's whole box behind the vertex's plane); ``culls``: lit probes whose object
  stage 3 culls (outside the light's 180 - C frustum);
- ``fallbacks`` (lq5's pairs of the probes sent to hq), ``clamped`` (hq frusta that
  cannot hold the light's box, clamped to 180 - C) and ``warnings`` from ``sample()``;
- a point *fails* for a method when its error exceeds ``FAIL`` or a lit probe got no
  light (missed, skipped or culled).

The flicker sweep compares frame-to-frame changes instead: ``error`` there is the mean
|dE - dE_true| / E_norm over probes and frames, ``jitter`` the rms of dE / rms of dE_true
(1 = the change is as large as the true one; above 1 the lighting pops).
"""
