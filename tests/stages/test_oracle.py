"""``sample()`` reproduces, bit for bit, the stored digests (``tests/stages/oracle.py``)
recorded from the implementation before stages 5-7 were compiled: every result array of
every scene in ``scenes/`` under hq, lq, lq5, each estimator, resolution="auto", global
mode and occluders="receivers"."""

from __future__ import annotations

import json

import pytest

from .oracle import DATA, cases, run_case

STORED = json.loads(DATA.read_text())


def test_the_oracle_covers_every_case() -> None:
    # A scene added to scenes/ without its digests would pass unnoticed otherwise.
    assert sorted(STORED) == sorted(f"{s}:{k}" for s, k in cases())


@pytest.mark.parametrize(("scene", "label"), [
    pytest.param(s, k, marks=[pytest.mark.slow] if s == "large.toml" else [])
    for s, k in cases()])
def test_sample_matches_the_stored_digests(scene: str, label: str) -> None:
    got = run_case(scene, label)
    want = STORED[f"{scene}:{label}"]
    assert {k: v for k, v in got.items() if v != want.get(k)} == {}
    assert set(got) == set(want)


@pytest.mark.parametrize("cases", [
    pytest.param([("boxes.toml", "hq16"), ("boxes.toml", "auto-hq"),
                  ("cornell.toml", "lq5-16-wr"), ("spot.toml", "hq12-w")], id="small"),
    pytest.param([("large.toml", "hq16")], id="large", marks=pytest.mark.slow)])
def test_one_thread_gives_the_stored_bits(cases: list) -> None:
    """The same digests with NUMBA_NUM_THREADS=1 (this process runs at the machine's
    threads): kernels that switch between a serial and a parallel loop by their work,
    and the parallel batches, give the same bits either way."""
    import os
    import subprocess
    import sys

    from .oracle import ROOT

    code = ("import json, sys\nfrom tests.stages.oracle import run_case\n"
            f"print(json.dumps([run_case(s, k) for s, k in {cases!r}]))")
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, check=True,
                         capture_output=True, text=True).stdout
    got = json.loads(out.strip().splitlines()[-1])
    for (s, k), digests in zip(cases, got, strict=True):
        assert digests == STORED[f"{s}:{k}"], (s, k)
