"""app.model and app.capture must stay free of Qt and VTK (ARCHITECTURE.md)."""

from __future__ import annotations

import pkgutil
import subprocess
import sys

import pytest

import app.capture
import app.model

FORBIDDEN = ("PySide6", "vtk", "vtkmodules", "pyvista", "pyvistaqt", "shiboken6")


def _modules(pkg) -> list[str]:
    return [pkg.__name__] + [m.name for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + ".")]


@pytest.mark.parametrize("layer", [app.model, app.capture], ids=["model", "capture"])
def test_layer_imports_no_qt_or_vtk(layer):
    mods = _modules(layer)
    code = (
        "import importlib, sys\n"
        f"for m in {mods!r}: importlib.import_module(m)\n"
        f"bad = sorted(k for k in sys.modules if k.split('.')[0] in {FORBIDDEN!r})\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    loaded = out.stdout.strip()
    assert loaded == "", f"{layer.__name__} pulled in GUI/VTK modules: {loaded}"
