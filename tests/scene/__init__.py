"""Tests of ``softocc.scene``; ``exporter()`` is ``tools/export_3ds.py`` as a module."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[2]
SCENES = ROOT / "scenes"


def exporter() -> ModuleType:
    """``tools/export_3ds.py`` imported once (tools/ is not a package)."""
    name = "softocc_tools_export_3ds"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / "export_3ds.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]
