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
