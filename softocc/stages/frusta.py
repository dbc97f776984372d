"""The frustum geometry the stages share now lives in ``softocc.geometry``; these two
names stay importable here for ``softocc.sampling`` until it imports them from there."""

from ..geometry import boxes_in_frusta, clusters

__all__ = ["boxes_in_frusta", "clusters"]
