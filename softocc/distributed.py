"""Stages 5-7 on a Dask cluster: ``softocc.sample(scene, ..., client=...)``.

Stages 1-4 and the per-row set-up (lit sides, unshadowed irradiance) run on the caller.
What every row shares (lights, occluder clusters, settings: ``stages.run.Stage57``) is
scattered to every worker once; the S sampled receiver rows are cut into contiguous
chunks, one task each, and every task runs ``stages.run.run_rows`` on its rows alone.  A
row's results depend on its own inputs only, so the assembled result is bit-identical to
the single-process one at any worker count and chunk size; ``resolution="auto"``, whose
levels come from every job's pilot in a pass, first maps a task over the chunks that draws
their pilots, picks the levels here from all of them and hands each chunk its slice with
its own pilots, so that only the jobs given a larger R are drawn again.  Tasks are pure:
a chunk whose worker dies runs again on another and gives the same bits.

Needs the extra ``softocc[dask]`` (``dask[distributed]``).  See docs/distributed.md for
the chunk-size rule and the measured overheads.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import pickle
import re
import socket
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from . import kernel_cache
from .auto import auto_pass_levels
from .stages.run import (
    LINE_FORMAT,
    PROGRESS_INTERVAL,
    Rows,
    RowsResult,
    Stage57,
    run_rows,
)

# Seconds to wait for a scheduler to answer before giving up with a clear error.
CONNECT_TIMEOUT = 5.0
# The chunk-size rule (docs/distributed.md): at least TASKS_PER_WORKER tasks per worker,
# so a slow or lost worker costs a fraction of the bake, but no task under MIN_TASK_ROWS
# rows (a task's fixed cost, ~20 ms measured here, is then ~10% of an hq R = 32 task's
# compute at ~11 us a row, less for more lights or a larger R) nor over MAX_TASK_ROWS (a
# chunk's inputs, passes and results stay within ~100 MB).
TASKS_PER_WORKER = 4
MIN_TASK_ROWS = 16384
MAX_TASK_ROWS = 131072
ADDRESS = re.compile(r"^(tcp|tls)://(\[[0-9a-fA-F:]+\]|[A-Za-z0-9.\-]+):(\d{1,5})$")


def _dask():  # noqa: ANN202 - the dask.distributed module
    try:
        import dask.distributed
    except ImportError as e:
        raise ImportError("softocc's distributed sampling needs Dask: pip install "
                          "'softocc[dask]' (dask[distributed])") from e
    return dask.distributed


def parse_address(text: str) -> str:
    """``text`` as a scheduler address "tcp://host:port" (a bare "host:port" gets tcp://),
    or "local"; ValueError saying what is wrong otherwise."""
    if text == "local":
        return text
    address = text if "://" in text else f"tcp://{text}"
    m = ADDRESS.match(address)
    if m is None or not 0 < int(m.group(3)) < 65536:
        raise ValueError(f"scheduler address {text!r}: expected 'local' or tcp://HOST:PORT "
                         "with a port in 1 ... 65535")
    return address


def check(client: object, timeout: float = CONNECT_TIMEOUT) -> None:
    """Fail fast, before any sampling, where ``client`` cannot work: ImportError without
    Dask, ValueError for something that is not a Client, "local" or an address,
    ConnectionError (an OSError) when nothing listens at the address within ``timeout``
    seconds."""
    distributed = _dask()
    if isinstance(client, distributed.Client):
        return
    if not isinstance(client, str):
        raise ValueError(f"client must be a dask.distributed.Client, a scheduler address or "
                         f"'local', got {type(client).__name__}")
    address = parse_address(client)
    if address == "local":
        return
    host, port = address.split("://", 1)[1].rsplit(":", 1)
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as e:
        raise ConnectionError(f"no Dask scheduler answers at {address} within {timeout:g} s "
                              f"({e.strerror or e})") from None


def local_client(workers: int | None = None):  # noqa: ANN201 - dask.distributed.Client
    """A Client of a new ``LocalCluster`` on this machine (loopback only): ``workers``
    processes (default one per core) of one Dask thread each, numba's threads shared out
    among them so they do not oversubscribe the cores.  Close it with ``close(client)``
    (or use ``local_cluster``)."""
    distributed = _dask()
    cores = os.cpu_count() or 1
    workers = cores if workers is None else workers
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    cluster = distributed.LocalCluster(
        n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
        dashboard_address=None, worker_dashboard_address=None,
        env={"NUMBA_NUM_THREADS": str(max(1, cores // workers))})
    return distributed.Client(cluster)


def close(client) -> None:  # noqa: ANN001 - dask.distributed.Client
    """Close ``client`` and then the cluster it made (``local_client``'s), in that order."""
    cluster = client.cluster
    client.close()
    if cluster is not None:
        cluster.close()


@contextlib.contextmanager
def local_cluster(workers: int | None = None) -> Iterator:
    """``with local_cluster(2) as client:``: ``local_client``, closed at the end."""
    client = local_client(workers)
    try:
        yield client
    finally:
        close(client)


def _connect(client: object) -> tuple:
    """(Client, whether we made it and must close it) for sample()'s ``client``."""
    distributed = _dask()
    if isinstance(client, distributed.Client):
        return client, False
    address = parse_address(client)
    if address == "local":
        return local_client(), True
    try:
        return distributed.Client(address, timeout=CONNECT_TIMEOUT), True
    except (OSError, TimeoutError) as e:
        raise ConnectionError(f"no Dask scheduler answers at {address} within "
                              f"{CONNECT_TIMEOUT:g} s ({e})") from None


def task_rows(S: int, workers: int) -> int:
    """Rows per task for S rows on ``workers`` workers (the rule of the module's
    constants); a ``dask.config`` value "softocc.task-rows" overrides it."""
    import dask

    given = dask.config.get("softocc.task-rows", None)
    if given is not None:
        if isinstance(given, bool) or not isinstance(given, int) or given < 1:
            raise ValueError(f"softocc.task-rows must be a positive integer, got {given!r}")
        return given
    return int(min(MAX_TASK_ROWS, max(MIN_TASK_ROWS,
                                      math.ceil(S / (TASKS_PER_WORKER * max(workers, 1))))))


class _Shared:
    """The scattered ``Stage57`` with a token naming this bake: a worker keeps its
    contexts (and their meshes) for the token across tasks, per thread (a context is not
    thread-safe), and drops them when another bake's token arrives."""

    def __init__(self, stage: Stage57, token: str) -> None:
        self.stage, self.token = stage, token


_local = threading.local()


def _contexts(token: str) -> dict:
    if getattr(_local, "token", None) != token:
        _local.token, _local.contexts = token, {}
    return _local.contexts


def _pilot_task(shared: _Shared, rows: Rows) -> tuple[list, dict]:
    """resolution="auto"'s first round on one chunk: its passes' pilots and counters."""
    part = run_rows(shared.stage, rows, pilot_only=True, contexts=_contexts(shared.token))
    return part.pilots, part.run


def _rows_task(shared: _Shared, rows: Rows, levels: dict | None,
               path: str | None) -> tuple[dict, RowsResult | None]:
    """Run one chunk; returns (meta, result), the result written to ``path`` instead when
    given (then None)."""
    t, compiled = time.perf_counter(), kernel_cache.COMPILES.seconds
    part = run_rows(shared.stage, rows, levels=levels, contexts=_contexts(shared.token))
    meta = {"worker": _worker_name(), "rows": len(rows), "jobs": part.run["jobs"],
            "seconds": time.perf_counter() - t,
            "compile seconds": kernel_cache.COMPILES.seconds - compiled}
    if path is None:
        return meta, part
    _write_chunk(Path(path), part)
    return meta, None


def _worker_name() -> str:
    from dask.distributed import get_worker

    try:
        return get_worker().address
    except ValueError:  # not on a worker (a synchronous scheduler)
        return "local"


def _write_chunk(path: Path, part: RowsResult) -> None:
    arrays = {k: getattr(part, k) for k in ("counts", "unoccluded", "resolution", "known",
                                            "w_occluded", "w_unoccluded")
              if getattr(part, k) is not None}
    if part.lq is not None:
        arrays |= dict(zip(("lq_vertex", "lq_pixels", "lq_in_view", "lq_lit"), part.lq,
                           strict=True))
    arrays["run"] = np.array(json.dumps(part.run))
    # Written under another name, then renamed: a chunk on disk is always complete.
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    with tmp.open("wb") as f:
        np.savez(f, **arrays)
    os.replace(tmp, path)


def _read_chunk(path: Path) -> RowsResult:
    with np.load(path) as z:
        a = {k: z[k] for k in z.files}
    lq = (tuple(a[k] for k in ("lq_vertex", "lq_pixels", "lq_in_view", "lq_lit"))
          if "lq_vertex" in a else None)
    run = json.loads(str(a["run"]))
    if "jobs per resolution" in run:  # JSON keys are strings
        run["jobs per resolution"] = {int(k): v for k, v in run["jobs per resolution"].items()}
    return RowsResult(a["counts"], a["unoccluded"], a["resolution"], a.get("w_occluded"),
                      a.get("w_unoccluded"), a["known"], run, lq)


def fingerprint(stage: Stage57, rows: Rows) -> str:
    """A hash of everything a chunk's results depend on (settings, lights, occluders,
    the rows' inputs) and softocc's version: a store made for other inputs is refused."""
    from . import __version__

    h = hashlib.sha256(repr((__version__, stage.method, stage.resolution, stage.estimator,
                             stage.tolerance, stage.backend, stage.c_deg,
                             stage.weighted)).encode())
    for a in (stage.occ_bounds, stage.corners, stage.centers, stage.origin, stage.cones,
              stage.color_mean, rows.rec.points, rows.rec.normals, rows.rec.eyes,
              rows.rec.near, rows.sides, rows.e_un, rows.far):
        if a is not None:
            a = np.ascontiguousarray(a)
            h.update(str((a.dtype.str, a.shape)).encode() + a.tobytes())
    h.update(pickle.dumps((stage.lights, stage.occ_parts), protocol=5))
    return h.hexdigest()


def _open_store(store: Path, key: str, bounds: list) -> tuple[list, list[Path]]:
    """The store's chunk layout (the one on disk where there is one) and chunk paths."""
    index = store / "index.json"
    if index.exists():
        meta = json.loads(index.read_text())
        if meta.get("fingerprint") != key:
            raise ValueError(f"store {store} holds another bake (other scene, settings or "
                             "softocc version): give an empty directory")
        bounds = [tuple(b) for b in meta["chunks"]]
    else:
        store.mkdir(parents=True, exist_ok=True)
        if any(store.iterdir()):
            raise ValueError(f"store {store}: not empty and no softocc index in it")
        tmp = store / ".index.json.tmp"
        tmp.write_text(json.dumps({"fingerprint": key, "chunks": bounds}))
        os.replace(tmp, index)
    return bounds, [store / f"rows-{a:010d}-{b:010d}.npz" for a, b in bounds]


def run(client: object, stage: Stage57, rows: Rows, progress: bool = False,
        store: str | Path | None = None) -> RowsResult:
    """``stages.run.run_rows`` over every row of ``rows``, chunk by chunk on the Dask
    cluster of ``client`` (a Client, a scheduler address or "local"); the merged result
    is the single-process one, bit for bit.  ``progress``: vertices done across the
    workers on stderr, and a summary per worker at the end.  ``store``: a directory the
    workers write each chunk to (.npz, one per chunk, and ``index.json``); a rerun with
    the same inputs skips the chunks already there.  Adds "distributed" to the run stats:
    workers, tasks, rows per task, chunks resumed, wall and busy seconds, the overhead
    (wall - busy / workers, seconds) and per worker its tasks, vertices, seconds and
    vertices per second."""
    client, owned = _connect(client)
    try:
        # Absolute: a worker's working directory need not be ours.
        return _run(client, stage, rows, progress,
                    None if store is None else Path(store).resolve())
    finally:
        if owned:
            close(client)


def _run(client, stage: Stage57, rows: Rows, progress: bool,  # noqa: ANN001 - Client
         store: Path | None) -> RowsResult:
    distributed = _dask()
    start = time.perf_counter()
    S = len(rows)
    if not S:  # nothing to sample: nothing to send
        return run_rows(stage, rows)
    workers = max(1, len(client.nthreads()))
    step = task_rows(S, workers)
    bounds = [(a, min(S, a + step)) for a in range(0, S, step)]
    key = fingerprint(stage, rows) if store is not None else uuid.uuid4().hex
    paths = [None] * len(bounds)
    if store is not None:
        bounds, paths = _open_store(store, key, bounds)
    token = key[:16]
    shared = client.scatter(_Shared(stage, token), broadcast=True)
    futures = []
    try:
        levels = [None] * len(bounds)
        auto = None
        if stage.resolution == "auto":
            futures = [client.submit(_pilot_task, shared, rows.slice(a, b),
                                     key=f"softocc-pilots-{token}-{a}")
                       for a, b in bounds]
            levels, auto = _levels(client.gather(futures), stage)
        todo = [i for i, p in enumerate(paths) if p is None or not p.exists()]
        futures = [client.submit(_rows_task, shared, rows.slice(*bounds[i]), levels[i],
                                 None if paths[i] is None else str(paths[i]),
                                 key=f"softocc-rows-{token}-{bounds[i][0]}")
                   for i in todo]
        bar = _Bar("sampling (dask)", S, S - sum(bounds[i][1] - bounds[i][0] for i in todo)) \
            if progress else None
        parts, metas = [None] * len(bounds), []
        which = {f.key: i for f, i in zip(futures, todo, strict=True)}
        for f in distributed.as_completed(futures):
            meta, part = f.result()  # a task's exception is raised here, with its message
            parts[which[f.key]] = part
            metas.append(meta)
            if bar is not None:
                bar.update(meta["rows"])
        wall = time.perf_counter() - start
        if bar is not None:
            bar.close()
    finally:
        client.cancel([*futures, shared])
    for i, p in enumerate(paths):
        if p is not None:
            parts[i] = _read_chunk(p)
    out = _merge(parts, bounds, stage)
    if auto is not None:
        out.run["auto"] = auto
    out.run["distributed"] = _summary(metas, workers, step, len(bounds) - len(todo), wall)
    if progress:
        _print_summary(out.run["distributed"])
    return out


def _levels(pilots: list[tuple[list, dict]], stage: Stage57) -> tuple[list[dict], dict]:
    """Per chunk the ``levels`` of its second round (``run_rows``): per pass its pilots
    and its jobs' slice of ``auto_pass_levels`` over every job of the pass (the chunks'
    jobs concatenated in row order are the single-process pass's), with its first round's
    counters; and the "auto" statistics summed over the passes.  A chunk may lack the last
    pass (lq5's hq fallbacks, run where some row needs one): it has no jobs there."""
    out = [{"passes": [], "run": run} for _, run in pilots]
    auto = {"pilot jobs": 0, "penumbra jobs": 0, "redrawn": 0, "modelled error": 0.0,
            "budget": 0.0}
    for k in range(max((len(p) for p, _ in pilots), default=0)):
        have = [i for i, (p, _) in enumerate(pilots) if k < len(p)]
        res, stats = auto_pass_levels([pilots[i][0][k] for i in have], stage.tolerance,
                                      stage.auto_model)
        for key, v in stats.items():
            auto[key] += v
        for i, r in zip(have, res, strict=True):
            piece = pilots[i][0][k]
            out[i]["passes"].append((piece[0], piece[1], r))
    return out, auto


def _merge(parts: list[RowsResult], bounds: list, stage: Stage57) -> RowsResult:
    """The chunks' results as one, rows in order; counters summed."""
    def cat(name: str) -> np.ndarray | None:
        arrays = [getattr(p, name) for p in parts]
        return None if arrays[0] is None else np.concatenate(arrays)

    run: dict = {}
    for p in parts:
        for k, v in p.run.items():
            if isinstance(v, dict):
                d = run.setdefault(k, {})
                for r, n in v.items():
                    d[r] = d.get(r, 0) + n
            else:
                run[k] = run.get(k, 0) + v
    if "jobs per resolution" in run:
        run["jobs per resolution"] = dict(sorted(run["jobs per resolution"].items()))
    lq = None
    if parts[0].lq is not None:
        lq = (np.concatenate([p.lq[0] + a for p, (a, _) in zip(parts, bounds, strict=True)]),
              *(np.concatenate([p.lq[i] for p in parts]) for i in (1, 2, 3)))
    return RowsResult(cat("counts"), cat("unoccluded"), cat("resolution"), cat("w_occluded"),
                      cat("w_unoccluded"), cat("known"), run, lq)


def _summary(metas: list[dict], workers: int, step: int, resumed: int, wall: float) -> dict:
    per: dict = {}
    for m in metas:
        w = per.setdefault(m["worker"], {"tasks": 0, "vertices": 0, "jobs": 0, "seconds": 0.0,
                                         "compile seconds": 0.0})
        w["tasks"] += 1
        for k in ("vertices", "jobs", "seconds", "compile seconds"):
            w[k] += m["rows" if k == "vertices" else k]
    for w in per.values():
        w["vertices per second"] = w["vertices"] / max(w["seconds"], 1e-9)
    busy = sum(m["seconds"] for m in metas)
    return {"workers": workers, "tasks": len(metas), "rows per task": step,
            "chunks resumed": resumed, "wall seconds": wall, "busy seconds": busy,
            "overhead seconds": max(0.0, wall - busy / workers), "per worker": per}


def _print_summary(s: dict) -> None:
    for name, w in sorted(s["per worker"].items()):
        print(f"worker {name}: {w['tasks']} tasks, {w['vertices']:,} vertices in "
              f"{w['seconds']:.1f} s ({w['vertices per second']:,.0f} vertices/s)",
              file=sys.stderr)
    print(f"dask: {s['tasks']} tasks of {s['rows per task']:,} rows on {s['workers']} "
          f"workers ({s['chunks resumed']} chunks resumed from the store), "
          f"{s['wall seconds']:.1f} s wall, overhead {s['overhead seconds']:.1f} s "
          "(wall - busy / workers)", file=sys.stderr)


class _Bar:
    """Vertices done across the workers: a tqdm bar on a terminal, else a line every
    PROGRESS_INTERVAL seconds (as ``stages.run._Progress``)."""

    def __init__(self, desc: str, total: int, done: int) -> None:
        from tqdm import tqdm

        self.desc, self.total, self.n = desc, total, done
        self.start = self.last = time.perf_counter()
        self.bar = (tqdm(desc=desc, total=total, initial=done, unit="vertex", leave=False)
                    if sys.stderr.isatty() else None)

    def update(self, n: int) -> None:
        self.n += n
        if self.bar is not None:
            self.bar.update(n)
        elif time.perf_counter() - self.last >= PROGRESS_INTERVAL or self.n == self.total:
            self._line()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()

    def _line(self) -> None:
        from tqdm import tqdm

        self.last = time.perf_counter()
        print(tqdm.format_meter(self.n, max(self.total, 1), self.last - self.start,
                                prefix=self.desc, unit="vertices",
                                bar_format=LINE_FORMAT.replace("{unit}s", "{unit}")),
              file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------------------
# Global illumination on a cluster: the hemicube gather in chunks of receivers, each
# chunk's form factors kept on its worker, each bounce a map over the chunks with the
# patch radiance broadcast (softocc.radiosity.global_illumination(client=...)).

GI_MIN_TASK_ROWS = 256  # a hemicube costs ~0.3-1 ms: >= 256 rows keeps ~20 ms overhead small
GI_MAX_TASK_ROWS = 16384


def gi_task_rows(V: int, workers: int) -> int:
    """Receivers per gather task: ceil(V / (4 workers)) within [GI_MIN_TASK_ROWS,
    GI_MAX_TASK_ROWS]; a ``dask.config`` value "softocc.gi-task-rows" overrides it."""
    import dask

    given = dask.config.get("softocc.gi-task-rows", None)
    if given is not None:
        if isinstance(given, bool) or not isinstance(given, int) or given < 1:
            raise ValueError(f"softocc.gi-task-rows must be a positive integer, got {given!r}")
        return given
    return int(min(GI_MAX_TASK_ROWS, max(GI_MIN_TASK_ROWS,
                                         math.ceil(V / (TASKS_PER_WORKER * max(workers, 1))))))


def _gather_task(setup: object, eyes: np.ndarray, near: np.ndarray, normals: np.ndarray,
                 chunk: int) -> object:
    """One chunk's form factors (scipy CSR, its receivers x the patches)."""
    import scipy.sparse as sp

    from .radiosity import gather

    ip, ix, d = gather(setup, eyes, near, normals, chunk)
    return sp.csr_matrix((d, ix, ip), shape=(len(eyes), len(setup.patches.corners)))


def _dot_task(F: object, radiance: np.ndarray) -> np.ndarray:
    return F @ radiance


class DistributedForms:
    """Form factors held on a cluster's workers in row chunks (``futures``, in row order):
    ``dot(radiance)`` is F @ radiance as a map over the chunks (the same bits as the
    whole matrix's product: each row's sum runs over its own entries in order),
    ``collect()`` the whole scipy CSR matrix."""

    def __init__(self, client: object, futures: list, shape: tuple[int, int],
                 shared: object = None) -> None:
        self.client, self.futures, self.shape = client, futures, shape
        self.shared = shared  # the scattered setup the chunks depend on

    def dot(self, radiance: np.ndarray) -> np.ndarray:
        """F @ ``radiance`` ((T, 3) patch radiance, broadcast to the workers)."""
        b = self.client.scatter(radiance, broadcast=True)
        parts = self.client.gather([self.client.submit(_dot_task, f, b, pure=False)
                                    for f in self.futures])
        self.client.cancel([b])
        return np.concatenate(parts) if parts else np.zeros((0, radiance.shape[1]))

    def collect(self) -> object:
        """The whole (V, T) scipy CSR matrix, the chunks stacked in row order."""
        import scipy.sparse as sp

        parts = self.client.gather(self.futures)
        return sp.vstack(parts, format="csr") if parts else sp.csr_matrix(self.shape)

    def release(self) -> None:
        """Drop the chunks (and the setup they were made from) from the workers."""
        self.client.cancel([*self.futures, *([] if self.shared is None else [self.shared])])


def gather_distributed(client: object, setup: object, eyes: np.ndarray, near: np.ndarray,
                       normals: np.ndarray, chunk: int = 1024) -> DistributedForms:
    """The hemicube form factors of ``softocc.radiosity.gather`` computed on ``client``'s
    workers (a Client), chunks of ``gi_task_rows`` receivers a task, ``setup`` scattered
    to every worker once.  Bit-identical to ``gather`` for any number of workers: a
    receiver's row depends on its own inputs only."""
    V = len(eyes)
    workers = max(1, len(client.nthreads()))
    step = gi_task_rows(V, workers)
    shared = client.scatter(setup, broadcast=True)
    token = uuid.uuid4().hex[:16]
    futures = [client.submit(_gather_task, shared, eyes[a:a + step], near[a:a + step],
                             normals[a:a + step], chunk, key=f"softocc-gi-{token}-{a}")
               for a in range(0, V, step)]
    distributed = _dask()
    distributed.wait(futures)
    for f in futures:
        if f.status == "error":
            f.result()  # a task's exception is raised here, with its message
    return DistributedForms(client, futures, (V, len(setup.patches.corners)), shared)


def connect(client: object) -> tuple:
    """(Client, whether it was made here and must be closed) for a ``client`` argument:
    a Client, "local" or a scheduler address."""
    return _connect(client)
