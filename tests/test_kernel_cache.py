"""The kernel cache: outside the package, versioned by the kernel sources, purged safely."""

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from softocc import kernel_cache as kc

ROOT = Path(__file__).resolve().parents[1]

# A small kernel (Lambert's polygon formula): compiles in seconds, loads from the cache.
PROBE = """
import json, numpy as np
from softocc import kernel_cache as kc
from softocc.lighting import polygon_irradiance
quad = np.array([[-1, -1, 2], [1, -1, 2], [1, 1, 2], [-1, 1, 2]], float)
e = polygon_irradiance(np.zeros((1, 3)), np.array([[0, 0, 1.0]]), quad,
                       np.array([[0, 2, 1], [0, 3, 2]]))
print(json.dumps({"entries": kc.INFO.entries, "compiled": kc.COMPILES.count,
                  "dir": str(kc.INFO.directory), "e": float(np.ravel(e)[0])}))
"""


def _probe(cache: Path) -> dict:
    env = {**os.environ, "SOFTOCC_CACHE_DIR": str(cache)}
    env.pop("NUMBA_CACHE_DIR", None)
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.splitlines()[-1])


def _package_cache_files() -> set[Path]:
    return {p for p in kc.PACKAGE.rglob("*") if p.suffix in (".nbi", ".nbc")}


@pytest.mark.slow
def test_kernels_cache_outside_the_package_and_load_on_the_second_run(tmp_path):
    before = _package_cache_files()
    first = _probe(tmp_path)
    second = _probe(tmp_path)
    assert _package_cache_files() == before  # nothing written next to the sources
    assert first["entries"] == 0 and first["compiled"] >= 1
    assert second["entries"] >= 1 and second["compiled"] == 0  # loaded, not compiled
    assert first["e"] == second["e"] > 0
    directory = Path(first["dir"])
    assert directory.parent == tmp_path and directory.name == f"kernels-{kc.INFO.digest}"
    assert any(directory.joinpath("lighting").glob("*.nbi")) or any(
        directory.glob("*.nbi"))


def test_cache_root_precedence(monkeypatch, tmp_path):
    for var in ("SOFTOCC_CACHE_DIR", "NUMBA_CACHE_DIR", "XDG_CACHE_HOME"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    if sys.platform.startswith("linux"):
        assert kc.cache_root() == tmp_path / "home" / ".cache" / "softocc"
        monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
        assert kc.cache_root() == tmp_path / "xdg" / "softocc"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))
    assert kc.cache_root() == tmp_path / "numba" / "softocc"
    monkeypatch.setenv("SOFTOCC_CACHE_DIR", str(tmp_path / "own"))
    assert kc.cache_root() == tmp_path / "own"


def test_digest_follows_kernel_sources_only(tmp_path):
    a, b = tmp_path / "a" / "softocc", tmp_path / "b" / "softocc"
    for d in (a, b):
        shutil.copytree(kc.PACKAGE, d, ignore=shutil.ignore_patterns("__pycache__"))
    # Two copies of the same sources (an install and a checkout) share one cache version.
    assert kc.source_digest(a) == kc.source_digest(b) == kc.INFO.digest
    (b / "cli.py").write_text((b / "cli.py").read_text() + "\n# not a kernel\n")
    assert kc.source_digest(b) == kc.INFO.digest
    # A constant of the kernels' ABI is compiled into the kernels: it counts, though the
    # file holds no kernel itself.
    (b / "raster" / "abi.py").write_text((b / "raster" / "abi.py").read_text() + "\n")
    assert kc.source_digest(b) != kc.INFO.digest
    names = {p.relative_to(a.resolve()).as_posix() for p in kc.kernel_sources(a)}
    assert {"raster/clip.py", "raster/draw.py", "raster/abi.py"} <= names
    assert "cli.py" not in names and "sampling.py" not in names


def test_purge_deletes_only_old_stamped_versions(tmp_path):
    made = []
    for i, name in enumerate(["kernels-old", "kernels-mid", "kernels-new"]):
        d = tmp_path / name
        (d / "raster").mkdir(parents=True)
        (d / "raster" / "x.nbi").write_bytes(b"x")
        (d / kc.STAMP).write_text(name)
        t = time.time() - 100 + 10 * i
        os.utime(d / kc.STAMP, (t, t))
        made.append(d)
    foreign = [tmp_path / "kernels-foreign", tmp_path / "softocc-user-data"]
    for d in foreign:
        d.mkdir()
        (d / "keep.txt").write_text("not ours")
    gone = kc.purge(tmp_path, keep=2, current=made[0])
    # The current version stays whatever its age; of the rest only the newest one stays.
    assert gone == [made[1]]
    assert made[0].is_dir() and made[2].is_dir() and not made[1].exists()
    assert all((d / "keep.txt").is_file() for d in foreign)
    assert sorted(kc.purge(tmp_path, keep=0)) == sorted([made[0], made[2]])
    assert all((d / "keep.txt").is_file() for d in foreign)
