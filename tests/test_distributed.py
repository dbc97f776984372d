"""softocc.sample(..., client=...): bit-identical to the single-process result on a Dask
LocalCluster (1 and 2 worker processes, threads too) for every method, estimator and
resolution="auto", at several chunk sizes; a worker killed mid-bake, an unreachable
scheduler, a failing task; the chunked on-disk store and its resumption; the CLI."""

from __future__ import annotations

import dataclasses
import functools
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import softocc
from softocc.result import ROW_ARRAYS
from softocc.sampling import sample
from tests.helpers import require_module

require_module("dask.distributed", "pip install 'softocc[dask]'")

import dask  # noqa: E402 - after the check
import dask.distributed  # noqa: E402

from softocc import distributed as sd  # noqa: E402 - after the dask check

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "scenes" / "boxes.toml"


@functools.cache
def _scene():  # noqa: ANN202 - Scene
    return softocc.load_scene(SCENE)


@functools.cache
def _reference(**kw):  # noqa: ANN003, ANN202 - SampleResult
    return sample(_scene(), mode="global", **kw)


def _identical(a, b) -> None:  # noqa: ANN001 - SampleResults
    for k in ROW_ARRAYS:
        x, y = getattr(a, k), getattr(b, k)
        assert (x is None) == (y is None), k
        if x is not None:
            assert x.dtype == y.dtype and x.shape == y.shape, k
            assert x.tobytes() == y.tobytes(), k  # bits, NaN and -0.0 included
    assert a.light_names == b.light_names
    for x, y in zip(a.object_vertices, b.object_vertices, strict=True):
        assert np.array_equal(x, y)
    sa, sb = a.stats["5-7 per vertex"], b.stats["5-7 per vertex"]
    for k in ("jobs", "queries", "queries known without drawing", "occluder_draws",
              "hq fallbacks", "fragments", "jobs per resolution"):
        assert sa.get(k) == sb.get(k), k


def _distributed(client, task_rows: int, **kw):  # noqa: ANN001, ANN003, ANN202
    with dask.config.set({"softocc.task-rows": task_rows}):
        return sample(_scene(), mode="global", client=client, **kw)


@pytest.fixture(scope="module")
def two():  # noqa: ANN201 - a Client of 2 worker processes
    with sd.local_cluster(2) as client:
        yield client


@pytest.fixture(scope="module")
def one():  # noqa: ANN201 - a Client of 1 worker process
    with sd.local_cluster(1) as client:
        yield client


FAST = [dict(method="hq", resolution=8), dict(method="lq5", resolution=8),
        dict(method="lq", resolution=8),
        dict(method="hq", resolution="auto", estimator="weighted_ratio")]


@pytest.mark.filterwarnings("ignore::UserWarning")  # lq's small lights at R = 8
@pytest.mark.parametrize("kw", FAST, ids=lambda kw: "-".join(map(str, kw.values())))
def test_two_workers_bit_identical(two, kw):
    r = _distributed(two, 700, **kw)
    _identical(_reference(**kw), r)
    d = r.stats["5-7 per vertex"]["distributed"]
    assert d["workers"] == 2 and d["tasks"] == -(-len(r.sampled.nonzero()[0]) // 700)
    assert sum(w["vertices"] for w in d["per worker"].values()) == r.sampled.sum()


SLOW = [dict(method=m, resolution=res, estimator=e)
        for m in ("hq", "lq", "lq5") for res in (8, "auto")
        for e in ("ratio", "weighted", "weighted_ratio")]


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("kw", SLOW, ids=lambda kw: "-".join(map(str, kw.values())))
def test_every_method_estimator_and_chunk_size_bit_identical(one, two, kw):
    # 13 rows a task: 344 tasks, odd chunk edges everywhere; 100,000: one task of every row.
    for client, task_rows in ((one, 997), (two, 13), (two, 100_000)):
        _identical(_reference(**kw), _distributed(client, task_rows, **kw))


@pytest.mark.filterwarnings("ignore:Port .* is already in use")  # the in-process http server
def test_one_worker_and_threads_bit_identical(one):
    kw = dict(method="lq5", resolution="auto", estimator="weighted")
    _identical(_reference(**kw), _distributed(one, 1500, **kw))
    # Worker threads of one process (processes=False): each thread keeps its own contexts.
    with dask.distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                       dashboard_address=None,
                                       worker_dashboard_address=None) as cluster, \
            dask.distributed.Client(cluster) as client:
        _identical(_reference(**kw), _distributed(client, 400, **kw))


def test_worker_killed_mid_bake_loses_nothing():
    kw = dict(method="hq", resolution=16, estimator="weighted_ratio")
    ref = _reference(**kw)
    with sd.local_cluster(2) as client:
        pids = client.run(os.getpid)
        out = {}
        bake = threading.Thread(target=lambda: out.update(r=_distributed(client, 150, **kw)))
        bake.start()
        victim = None
        deadline = time.monotonic() + 120
        while victim is None and time.monotonic() < deadline:
            busy = [w for w, tasks in client.processing().items()
                    if any("softocc-rows" in str(t) for t in tasks)]
            victim = busy[0] if busy else None
            time.sleep(0.05)
        assert victim is not None and bake.is_alive(), "the bake ended before the kill"
        os.kill(pids[victim], signal.SIGKILL)  # the worker process dies at once
        bake.join(timeout=300)
        assert "r" in out, "the bake did not finish"
        _identical(ref, out["r"])


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_scheduler_fails_fast_and_clearly():
    address = f"tcp://127.0.0.1:{_free_port()}"  # nothing listens there
    t = time.monotonic()
    with pytest.raises(ConnectionError, match="no Dask scheduler answers at tcp://127.0.0.1"):
        sample(_scene(), mode="global", client=address)
    assert time.monotonic() - t < sd.CONNECT_TIMEOUT + 5
    for bad in ("tcp://127.0.0.1", "http://127.0.0.1:8786", "tcp://127.0.0.1:99999"):
        with pytest.raises(ValueError, match="scheduler address"):
            sample(_scene(), client=bad)
    with pytest.raises(ValueError, match="client must be"):
        sample(_scene(), client=42)


def test_task_exception_surfaces_with_its_message(two, monkeypatch):
    real = sd.run

    def broken(client, stage, rows, **kw):  # noqa: ANN001, ANN003, ANN202
        pos, tri, name = stage.occ_parts[0]
        bad = dataclasses.replace(stage, occ_parts=[(pos, tri + len(pos), name)])
        return real(client, bad, rows, **kw)

    monkeypatch.setattr(sd, "run", broken)
    with pytest.raises(ValueError, match=r"triangle indices must lie in \[0, "):
        _distributed(two, 2000, method="hq", resolution=8)


def test_without_dask_the_message_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "dask.distributed", None)
    with pytest.raises(ImportError, match=r"softocc\[dask\]"):
        sample(_scene(), client="local")


def test_store_written_chunk_by_chunk_and_resumed(two, tmp_path):
    kw = dict(method="lq5", resolution=8, estimator="weighted_ratio")
    ref = _reference(**kw)
    store = tmp_path / "bake"
    r = _distributed(two, 600, store=store, **kw)
    _identical(ref, r)
    chunks = sorted(store.glob("rows-*.npz"))
    assert len(chunks) == r.stats["5-7 per vertex"]["distributed"]["tasks"] == 8
    for c in chunks[1:6:2]:  # as if the bake had been cut short
        c.unlink()
    # Another chunk size asked for: the store's own layout is kept.
    r = _distributed(two, 1000, store=store, **kw)
    d = r.stats["5-7 per vertex"]["distributed"]
    assert (d["chunks resumed"], d["tasks"]) == (5, 3)
    _identical(ref, r)
    r = _distributed(two, 600, store=store, **kw)
    assert r.stats["5-7 per vertex"]["distributed"]["tasks"] == 0
    _identical(ref, r)
    with pytest.raises(ValueError, match="holds another bake"):
        _distributed(two, 600, store=store, method="hq", resolution=8)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "x").write_text("")
    with pytest.raises(ValueError, match="not empty"):
        _distributed(two, 600, store=tmp_path / "other", **kw)
    with pytest.raises(ValueError, match="needs a client"):
        sample(_scene(), store=store)


INTERRUPTED = r'''
import sys
import dask
import softocc
from softocc import distributed as sd

if __name__ == "__main__":
    with sd.local_cluster(1) as client, dask.config.set({"softocc.task-rows": 150}):
        softocc.sample(softocc.load_scene(sys.argv[1]), mode="global", method="hq",
                       resolution=16, client=client, store=sys.argv[2])
'''


@pytest.mark.slow
def test_interrupted_bake_resumes_bit_identical(two, tmp_path):
    store = tmp_path / "bake"
    script = tmp_path / "bake.py"
    script.write_text(INTERRUPTED)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, str(script), str(SCENE), str(store)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.monotonic() + 240
    while len(list(store.glob("rows-*.npz"))) < 3 and time.monotonic() < deadline:
        assert proc.poll() is None, "the bake ended before it was interrupted"
        time.sleep(0.05)
    os.killpg(proc.pid, 9)  # the client, its cluster and its workers, mid-bake
    proc.wait()
    done = len(list(store.glob("rows-*.npz")))
    assert 3 <= done < 30
    kw = dict(method="hq", resolution=16)
    r = _distributed(two, 150, store=store, **kw)
    assert r.stats["5-7 per vertex"]["distributed"]["chunks resumed"] >= done
    _identical(_reference(**kw), r)


def test_progress_counts_vertices_and_sums_up_the_workers(two, capsys):
    r = _distributed(two, 1500, method="hq", resolution=8, progress=True)
    err = capsys.readouterr().err
    n = int(r.sampled.sum())
    assert f"{n}/{n} vertices (100%)" in err
    assert err.count("vertices/s)") == len(r.stats["5-7 per vertex"]["distributed"][
        "per worker"])
    assert "overhead" in err and "3 tasks of 1,500 rows on 2 workers" in err


def test_cli_scheduler(tmp_path, capsys):
    from softocc.cli import main

    def run(*argv):  # noqa: ANN002, ANN202
        rc = main(["render", str(SCENE), "--resolution", "8", "--mode", "global", *argv])
        return rc, capsys.readouterr()

    for argv, message in [(["--scheduler", "tcp://127.0.0.1"], "scheduler address"),
                          (["--scheduler", f"127.0.0.1:{_free_port()}"],
                           "no Dask scheduler answers"),
                          (["--workers", "2"], "need --scheduler"),
                          (["--scheduler", "tcp://127.0.0.1:1", "--workers", "2"],
                           "--workers needs --scheduler local")]:
        rc, out = run(*argv)
        assert rc == 2 and out.err.count("\n") == 1 and message in out.err, out.err
    data = tmp_path / "v.npz"
    rc, out = run("--scheduler", "local", "--workers", "1", "--quiet", "--vertex-data",
                  str(data), "--store", str(tmp_path / "bake"))
    assert rc == 0, out.err
    with np.load(data) as z:
        assert z["counts"].tobytes() == _reference(resolution=8).counts.tobytes()
    assert (tmp_path / "bake" / "index.json").exists()
