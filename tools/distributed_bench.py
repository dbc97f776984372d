"""Figures of docs/distributed.md: ``softocc.sample(..., client=...)`` on this machine.

    python tools/distributed_bench.py [--vertices 1000000] [--out out/distributed]

- the scheduler's rate: no-op tasks per second through a 2-worker LocalCluster;
- per-task overhead by chunk size on the 100k-vertex floor scene (tools/scaling.py):
  (wall x workers - busy) / tasks, busy the tasks' own seconds;
- the large floor scene (``--vertices``, hq, R = 32, global mode): plain ``sample()``
  against 1 and 2 worker processes, each result checked bit-identical to the plain one;
- bytes per result row (a chunk's .npz on disk, divided by its rows).

Writes ``distributed.json`` and prints the tables in Markdown.  Every bake is run once
after a warm-up of the same kind (kernels loaded, workers started).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import dask

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scaling import floor_scene  # noqa: E402 - the tools folder, added above

from softocc import distributed as sd  # noqa: E402
from softocc.result import ROW_ARRAYS  # noqa: E402
from softocc.sampling import sample  # noqa: E402


def _noop(x: int) -> int:
    return x


def scheduler_rate(client, n: int = 4000) -> float:  # noqa: ANN001 - Client
    """No-op tasks per second, submitted at once and gathered."""
    client.gather(client.map(_noop, range(100), pure=False))  # warm
    t = time.perf_counter()
    client.gather(client.map(_noop, range(n), pure=False))
    return n / (time.perf_counter() - t)


def _bake(scene, client, rows: int | None, **kw) -> tuple:  # noqa: ANN001, ANN003
    t = time.perf_counter()
    with dask.config.set({"softocc.task-rows": rows}):
        r = sample(scene, client=client, **kw)
    return r, time.perf_counter() - t


def _same(a, b) -> bool:  # noqa: ANN001 - SampleResults
    return all((getattr(a, k) is None and getattr(b, k) is None)
               or getattr(a, k).tobytes() == getattr(b, k).tobytes() for k in ROW_ARRAYS)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vertices", type=int, default=1_000_000)
    ap.add_argument("--out", default="out/distributed")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    kw = dict(method="hq", resolution=32, mode="global", receivers=["floor"])
    fig: dict = {}

    with sd.local_cluster(2) as two:
        fig["no-op tasks per second (2 workers)"] = scheduler_rate(two)
        mid = floor_scene(100_000)
        plain = sample(mid, **kw)
        rows = []
        _bake(mid, two, 8192, **kw)  # warm: workers load their kernels
        for step in (256, 1024, 4096, 16384, 65536):
            r, wall = _bake(mid, two, step, **kw)
            d = r.stats["5-7 per vertex"]["distributed"]
            assert _same(plain, r)
            rows.append({"rows per task": step, "tasks": d["tasks"], "wall seconds": wall,
                         "busy seconds": d["busy seconds"],
                         "overhead per task ms": 1e3 * max(0.0, d["wall seconds"] * 2
                                                           - d["busy seconds"]) / d["tasks"]})
        fig["chunk sizes (100k vertices, 2 workers)"] = rows
        with tempfile.TemporaryDirectory() as store:
            r, _ = _bake(mid, two, 16384, store=store, **kw)
            files = sorted(Path(store).glob("rows-*.npz"))
            fig["bytes per result row on disk (hq, 1 light, ratio)"] = \
                files[0].stat().st_size / 16384

    big = floor_scene(args.vertices)
    sample(floor_scene(10_000), **kw)  # warm
    t = time.perf_counter()
    plain = sample(big, **kw)
    plain_s = time.perf_counter() - t
    runs = [{"how": "plain sample()", "seconds": plain_s,
             "stages 5-7 seconds": plain.stats["5-7 per vertex"]["seconds"]}]
    for n in (1, 2):
        with sd.local_cluster(n) as client:
            _bake(floor_scene(10_000), client, None, **kw)  # warm
            r, wall = _bake(big, client, None, **kw)
            d = r.stats["5-7 per vertex"]["distributed"]
            runs.append({"how": f"{n} worker{'s' * (n > 1)}", "seconds": wall,
                         "stages 5-7 seconds": r.stats["5-7 per vertex"]["seconds"],
                         "tasks": d["tasks"], "rows per task": d["rows per task"],
                         "overhead seconds": d["overhead seconds"],
                         "identical": _same(plain, r)})
    fig[f"{len(plain.sampled):,} rows ({int(plain.sampled.sum()):,} sampled), hq R = 32"] = runs
    (out / "distributed.json").write_text(json.dumps(fig, indent=1, default=float))
    print(json.dumps(fig, indent=1, default=float))


if __name__ == "__main__":
    main()
