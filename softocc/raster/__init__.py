"""The numba kernels of the software backend: transform, clip, setup, fragment, draw.

Numba's on-disk cache (``cache=True``) checks only the timestamp of the file that holds a
function, not of the modules it calls, so editing ``clip.py`` would leave ``draw.py``'s
cached ``draw_mesh`` running the old clipper.  Before any kernel is loaded, this package
compares a hash of every kernel source with the one stamped next to the cache and drops
the package's cache entries when they differ.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

_HERE = Path(__file__).resolve().parent
_SOURCES = sorted(_HERE.glob("*.py")) + [_HERE.parent / "pipeline" / "state.py"]


def _purge_stale_cache() -> None:
    digest = hashlib.sha256()
    for src in _SOURCES:
        digest.update(src.read_bytes())
    stamp_text = digest.hexdigest()
    cache = Path(os.environ["NUMBA_CACHE_DIR"]) if os.environ.get("NUMBA_CACHE_DIR") else None
    dirs = [_HERE / "__pycache__"]
    if cache is not None:
        dirs += [d for d in cache.rglob("*") if d.is_dir() and "softocc" in str(d)]
    for d in dirs:
        stamp = d / "softocc-sources.sha256"
        try:
            if stamp.read_text() == stamp_text:
                continue
        except OSError:
            pass
        try:
            for f in list(d.glob("*.nbi")) + list(d.glob("*.nbc")):
                f.unlink(missing_ok=True)
            d.mkdir(parents=True, exist_ok=True)
            stamp.write_text(stamp_text)
        except OSError:
            pass  # a read-only install: numba then uses its user-wide cache directory


_purge_stale_cache()
