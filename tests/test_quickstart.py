"""The README's Quick start on a fresh virtual environment, as a new user runs it.

Line 1 (install, main job), line 2 (test extras, tests), the main job again from outside
the checkout, then line 1 once more over the editable install and the main job again: each
step must leave a working ``softocc``, and no install may leave files pip does not know of
(numba's cache once did: they outlived an uninstall and shadowed the editable install).
The inner test run of line 2 is restricted to the README and kernel-cache tests
(``SOFTOCC_QUICKSTART_INNER``, see conftest.py): this suite is the whole run already.
"""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow


def _quick_start() -> list[str]:
    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Quick start\n\n```sh\n(.*?)```", text, re.S).group(1)
    return [ln for ln in block.splitlines() if ln.strip()]


def _checkout_copy(dest: Path) -> None:
    """The checkout's files as a fresh clone of this work tree would have them."""
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT,
                           check=True, capture_output=True).stdout.decode().split("\0")
    for name in filter(None, files):
        src = ROOT / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)


def _unrecorded(venv: Path) -> list[str]:
    """Files under site-packages/softocc that no pip RECORD lists (what an uninstall
    leaves behind)."""
    site = next(venv.glob("lib/python*/site-packages"))
    pkg = site / "softocc"
    if not pkg.exists():
        return []
    recorded = set()
    for record in site.glob("softocc-*.dist-info/RECORD"):
        for line in record.read_text().splitlines():
            recorded.add((site / line.split(",")[0]).resolve())
    return sorted(str(p.relative_to(site)) for p in pkg.rglob("*")
                  if p.is_file() and p.resolve() not in recorded)


def test_quick_start_commands_in_any_order(tmp_path):
    if (shutil.which("git") is None or not (ROOT / ".git").exists()) \
            and os.environ.get("CI") != "true":  # CI runs in a clone: there this must run
        pytest.skip("needs a git checkout to copy")
    line1, line2 = _quick_start()
    repo, elsewhere = tmp_path / "softocc", tmp_path / "elsewhere"
    repo.mkdir()
    elsewhere.mkdir()
    _checkout_copy(repo)
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "PYTHONSAFEPATH")}
    env.update(PATH=f"{venv / 'bin'}{os.pathsep}{env['PATH']}", VIRTUAL_ENV=str(venv),
               PIP_DISABLE_PIP_VERSION_CHECK="1", SOFTOCC_QUICKSTART_INNER="1")
    cornell = repo / "scenes" / "cornell.toml"
    main_job = f"softocc render {cornell} -o again.png --quiet"

    def sh(command: str, cwd: Path) -> str:
        r = subprocess.run(["bash", "-c", command], cwd=cwd, env=env, capture_output=True,
                           text=True, timeout=1500)
        assert r.returncode == 0, f"{command!r} in {cwd} failed:\n{r.stdout[-3000:]}\n" \
                                  f"{r.stderr[-3000:]}"
        return r.stdout

    out = sh(line1, repo)
    assert "stage 5-7" in out and (repo / "cornell.png").stat().st_size > 1000
    assert _unrecorded(venv) == []  # an uninstall removes everything the run wrote
    out = sh(line2, repo)
    assert re.search(r"\d+ passed", out) and "failed" not in out
    for cwd in (elsewhere, repo):
        sh(main_job, cwd)
        assert (cwd / "again.png").stat().st_size > 1000
    where = sh("python -c 'import softocc; print(softocc.__file__)'", elsewhere)
    assert Path(where.strip()).resolve() == (repo / "softocc" / "__init__.py").resolve()
    # And back: line 1 over the editable install, the main job from outside.
    sh(line1, repo)
    assert _unrecorded(venv) == []
    (elsewhere / "again.png").unlink()
    sh(main_job, elsewhere)
    assert (elsewhere / "again.png").stat().st_size > 1000
