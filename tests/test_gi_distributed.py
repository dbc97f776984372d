"""global_illumination(client=...): the hemicube gather in chunks on a Dask LocalCluster,
each bounce a map over the chunks with the patch radiance broadcast, bit-identical to the
single process on 1 and 2 worker processes and at several chunk sizes."""

from __future__ import annotations

import pytest

from tests.helpers import require_module

require_module("dask.distributed", "pip install 'softocc[dask]'")

import dask  # noqa: E402 - after the check

from softocc import distributed as sd  # noqa: E402 - after the dask check
from softocc.radiosity import global_illumination  # noqa: E402

from .test_radiosity import closed_room  # noqa: E402


def _same(a, b) -> None:  # noqa: ANN001 - GIResults
    for k in ("positions", "normals", "direct", "indirect", "total"):
        x, y = getattr(a, k), getattr(b, k)
        assert x.dtype == y.dtype and x.shape == y.shape, k
        assert x.tobytes() == y.tobytes(), k
    fa, fb = a.form_factors, b.form_factors
    for k in ("indptr", "indices", "data"):
        assert getattr(fa, k).tobytes() == getattr(fb, k).tobytes(), k
    assert a.changes == b.changes


def test_distributed_gi_is_bit_identical_on_1_and_2_workers():
    # A closed room lit by a small light, sub-patches and hidden elements on (the
    # defaults): the workers gather chunks of receivers; the bounces map over them.
    scn = closed_room(albedo=0.6, light_size=0.5)
    kw = {"resolution": 16, "bounces": 3, "elements": 1.0}
    one = global_illumination(scn, **kw)
    assert one.stats["receivers"] > len(one.positions)  # hidden elements gathered too
    assert one.indirect.sum() > 0.2 * one.direct.sum()  # a real bounce, not zeros
    for workers, rows in ((1, None), (2, None), (2, 37)):
        with sd.local_cluster(workers) as client:
            with dask.config.set({"softocc.gi-task-rows": rows}):
                got = global_illumination(scn, client=client, **kw)
        _same(one, got)


def test_gi_task_rows_rule():
    assert sd.gi_task_rows(100, 2) == sd.GI_MIN_TASK_ROWS
    assert sd.gi_task_rows(80_000, 2) == 10_000  # 4 tasks a worker
    assert sd.gi_task_rows(10**7, 2) == sd.GI_MAX_TASK_ROWS
    with dask.config.set({"softocc.gi-task-rows": 0}), pytest.raises(ValueError):
        sd.gi_task_rows(100, 2)
