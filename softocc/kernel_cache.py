"""Where numba's compiled kernels are cached: a per-user directory, never the package.

numba's default (``cache=True``) writes ``.nbi`` / ``.nbc`` files into ``__pycache__``
next to each source.  For an installed package those files are not in pip's record: they
survive ``pip uninstall`` and leave ``site-packages/softocc/`` behind as a namespace
package that shadows a later editable install.  And numba checks only the timestamp of the
file holding a function, not of the modules it calls, so an edited ``clip.py`` could leave
``draw.py``'s cached ``draw_mesh`` running the old clipper.

So every softocc kernel is cached under one directory per version of the kernel sources::

    <root>/kernels-<digest>/<subpackage>/   e.g. ~/.cache/softocc/kernels-3f2a.../raster/

``<digest>`` hashes the source of every softocc module that holds or feeds a kernel (and
numba's and Python's versions); the entry stamp is that digest, not a file time, so two
installs of the same sources (``pip install .`` and ``pip install -e .``) share one cache.
The root is ``$SOFTOCC_CACHE_DIR``, else ``$NUMBA_CACHE_DIR/softocc``, else the user's
cache directory (``$XDG_CACHE_HOME/softocc`` or ``~/.cache/softocc``; ``~/Library/Caches``
on macOS, ``%LOCALAPPDATA%`` on Windows), else a folder in the temporary directory.
Old versions are purged when more than ``KEEP`` exist: only folders named ``kernels-*``
that hold softocc's own stamp file are ever deleted.
"""

from __future__ import annotations

import ast
import hashlib
import os
import re
import shutil
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from types import FunctionType

import numba
from numba.core import caching, event

PACKAGE = Path(__file__).resolve().parent
STAMP = "softocc-kernels.stamp"  # marks a folder as softocc's own: the purge deletes no other
KEEP = 8  # kernel versions kept side by side (several checkouts or installs of one user)
_PREFIX = "kernels-"
# A module holds kernels when it compiles something: njit, an intrinsic, the NO_ALLOC options.
_KERNEL = re.compile(r"\bnjit\b|\bintrinsic\b|\bNO_ALLOC\b")


def cache_root() -> Path:
    """The directory holding every version of softocc's kernel cache (not created here)."""
    if os.environ.get("SOFTOCC_CACHE_DIR"):
        return Path(os.environ["SOFTOCC_CACHE_DIR"]).expanduser()
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"]).expanduser() / "softocc"
    if sys.platform == "win32" and os.environ.get("LOCALAPPDATA"):
        return Path(os.environ["LOCALAPPDATA"]) / "softocc" / "Cache"
    if sys.platform == "darwin":
        return Path.home() / "Library" / "Caches" / "softocc"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "softocc"


def _imports(path: Path) -> list[Path]:
    """The softocc modules that ``path`` imports relatively (``from .x import``)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.level > 0:
            base = path.parent
            for _ in range(node.level - 1):
                base = base.parent
            parts = node.module.split(".") if node.module else []
            target = base.joinpath(*parts)
            names = [target / f"{a.name}.py" for a in node.names] if not parts else []
            for cand in [target.with_suffix(".py"), target / "__init__.py", *names]:
                if cand.is_file():
                    out.append(cand.resolve())
    return out


def kernel_sources(package: Path = PACKAGE) -> list[Path]:
    """Every module of ``package`` (softocc's folder) that holds a numba kernel, and every
    module of it those import (their constants and helpers are compiled into the kernels),
    as sorted absolute paths."""
    package = package.resolve()
    todo = [p.resolve() for p in package.rglob("*.py")
            if _KERNEL.search(p.read_text(encoding="utf-8")) and p.name != "kernel_cache.py"]
    seen: set[Path] = set()
    while todo:
        p = todo.pop()
        if p not in seen:
            seen.add(p)
            todo.extend(_imports(p))
    return sorted(seen)


def source_digest(package: Path = PACKAGE) -> str:
    """The version of ``package``'s kernels: a hex digest of their sources (with their
    paths inside the package) and of numba's and Python's versions."""
    package = package.resolve()
    h = hashlib.sha256(f"{numba.__version__} {sys.version}".encode())
    for p in kernel_sources(package):
        h.update(p.relative_to(package).as_posix().encode() + b"\0" + p.read_bytes())
    return h.hexdigest()[:20]


@dataclass(frozen=True)
class CacheInfo:
    """Where this process caches its kernels: ``directory`` (this version's folder),
    ``root`` (all versions), ``digest`` (of the kernel sources), ``entries`` (compiled
    kernel index files present when softocc was imported: 0 means a first, compiling run)."""

    root: Path
    directory: Path
    digest: str
    entries: int


def _usable(directory: Path) -> bool:
    try:
        directory.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=directory).close()
        return True
    except OSError:
        return False


def _select() -> CacheInfo:
    digest = source_digest()
    root = cache_root()
    for base in (root, Path(tempfile.gettempdir()) / f"softocc-{os.getuid()}"
                 if hasattr(os, "getuid") else Path(tempfile.gettempdir()) / "softocc"):
        directory = base / f"{_PREFIX}{digest}"
        if _usable(directory):
            # The stamp's time is the version's last use, which the purge goes by.
            (directory / STAMP).write_text(digest)
            entries = sum(1 for _ in directory.rglob("*.nbi"))
            return CacheInfo(base, directory, digest, entries)
    raise OSError(f"softocc: no writable kernel cache directory ({root}); set "
                  "SOFTOCC_CACHE_DIR to a writable folder")


def cached_entries() -> int:
    """The number of compiled-kernel index files in this version's cache folder now (0: the
    next kernel call compiles)."""
    return sum(1 for _ in INFO.directory.rglob("*.nbi"))


def purge(root: Path, keep: int = KEEP, current: Path | None = None) -> list[Path]:
    """Delete all but the ``keep`` most recently used kernel versions under ``root`` (never
    ``current``); only folders named ``kernels-*`` holding softocc's stamp file are
    touched.  Returns the folders deleted."""
    versions = []
    for d in root.glob(f"{_PREFIX}*"):
        stamp = d / STAMP
        if d.is_dir() and stamp.is_file() and d != current:
            try:
                versions.append((stamp.stat().st_mtime, d))
            except OSError:
                continue  # another process purged it meanwhile
    versions.sort(reverse=True)
    gone = []
    for _, d in versions[max(keep - (current is not None), 0):]:
        shutil.rmtree(d, ignore_errors=True)
        gone.append(d)
    return gone


class _Locator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):
    """numba cache locator for softocc's own functions: the versioned user directory."""

    def __init__(self, py_func: FunctionType, py_file: str) -> None:
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        sub = Path(py_file).resolve().parent.relative_to(PACKAGE)
        self._cache_path = str(INFO.directory.joinpath(*sub.parts))

    def get_cache_path(self) -> str:
        return self._cache_path

    def get_source_stamp(self) -> str:
        return INFO.digest  # the digest covers this file and every kernel it calls

    @classmethod
    def from_function(cls, py_func: FunctionType, py_file: str) -> _Locator | None:
        try:
            Path(py_file).resolve().relative_to(PACKAGE)
        except ValueError:
            return None  # not softocc's: numba's own locators decide
        return super().from_function(py_func, py_file)


def _install() -> CacheInfo:
    info = _select()
    # numba 0.61 made the class public; older releases call it _CacheImpl.
    impl = vars(caching).get("CacheImpl") or vars(caching)["_CacheImpl"]
    if _Locator not in impl._locator_classes:
        impl._locator_classes.insert(0, _Locator)
    return info


INFO = _install()
purge(INFO.root, current=INFO.directory)


class _CompileTimer(event.Listener):
    """Sums the wall time of outermost numba compilations (cache misses) in this process."""

    def __init__(self) -> None:
        self.seconds = 0.0
        self.count = 0
        self._depth = 0
        self._start = 0.0
        self._lock = threading.Lock()

    def on_start(self, ev: event.Event) -> None:
        with self._lock:
            if self._depth == 0:
                self._start = time.perf_counter()
            self._depth += 1

    def on_end(self, ev: event.Event) -> None:
        with self._lock:
            self._depth -= 1
            if self._depth == 0:
                self.seconds += time.perf_counter() - self._start
                self.count += 1


COMPILES = _CompileTimer()
event.register("numba:compile", COMPILES)

