"""Shared pytest setup: hypothesis profiles (CI runs more examples, deterministically)."""

import os

from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci", max_examples=200, derandomize=True, deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile(
    "dev", max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("ci" if os.environ.get("CI") == "true" else "dev")


def pytest_collection_modifyitems(config, items):  # noqa: ANN001, ANN201 - pytest hook
    # tests/test_quickstart.py runs the README's test command inside a fresh venv; there the
    # README and kernel-cache tests stand for the suite (the outer run is the whole suite).
    if os.environ.get("SOFTOCC_QUICKSTART_INNER"):
        keep = [i for i in items if i.path.name in ("test_readme.py", "test_kernel_cache.py")]
        config.hook.pytest_deselected(items=[i for i in items if i not in keep])
        items[:] = keep
