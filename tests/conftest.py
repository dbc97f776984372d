"""Shared pytest setup: hypothesis profiles (CI runs more examples, deterministically)."""

import functools
import importlib.util
import inspect
import os

import pytest

# Without the test extras every module fails to import, each with its own traceback: say
# once what is missing and how to install it instead (pytest_configure, before collection).
_MISSING = [m for m in ("numpy", "numba", "trimesh", "skimage", "hypothesis", "scipy")
            if importlib.util.find_spec(m) is None]


def pytest_configure(config):
    if _MISSING:
        pytest.exit(f"softocc's dependencies are not installed ({', '.join(_MISSING)}): run "
                    "pip install -e \".[test]\" first (the README's test command)", returncode=4)
    _hypothesis_profiles()


def _hypothesis_profiles() -> None:
    from hypothesis import HealthCheck, settings

    settings.register_profile(
        "ci", max_examples=200, derandomize=True, deadline=None,
        suppress_health_check=[HealthCheck.too_slow],
    )
    settings.register_profile(
        "dev", max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow],
    )
    settings.register_profile(
        "fast", max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow],
    )
    # HYPOTHESIS_PROFILE=fast for a quick look; CI runs "ci"; tests scale their share of
    # it (tests.helpers.examples) instead of hard-coding counts.
    settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE")
                          or ("ci" if os.environ.get("CI") == "true" else "dev"))


def pytest_collection_modifyitems(config, items):
    # The gl and ray markers follow what a test touches: the adapter's tests and any test
    # naming the moderngl backend; the modules that use the Embree reference.
    for item in items:
        if "adapters" in item.path.parts or "moderngl" in item.nodeid:
            item.add_marker(pytest.mark.gl)
        module = getattr(item, "module", None)
        if module is not None and "softocc.reference" in _source(module):
            item.add_marker(pytest.mark.ray)
    # tests/test_quickstart.py runs the README's test command inside a fresh venv; there the
    # README and kernel-cache tests stand for the suite (the outer run is the whole suite).
    if os.environ.get("SOFTOCC_QUICKSTART_INNER"):
        keep = [i for i in items if i.path.name in ("test_readme.py", "test_kernel_cache.py")]
        config.hook.pytest_deselected(items=[i for i in items if i not in keep])
        items[:] = keep


@functools.cache
def _source(module: object) -> str:
    try:
        return inspect.getsource(module)
    except (OSError, TypeError):
        return ""
