"""The layers (ARCHITECTURE.md, README "Layout"): app.model and app.capture stay free of Qt and
VTK, every import follows the layer order, and the method's stages do not call the studio."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import app
import app.capture
import app.model

FORBIDDEN = ("PySide6", "vtk", "vtkmodules", "pyvista", "pyvistaqt", "shiboken6")


def _modules(pkg) -> list[str]:
    """Every module of the package ``pkg``, itself included."""
    return [m for m, _ in _all_modules() if m == pkg.__name__ or m.startswith(pkg.__name__ + ".")]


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


# ------------------------------------------------------------------------- the layer order
#: The documented order (README, "Layout"): a module may import from its own layer and from the
#: layers before it, never from a later one. ``app.errors``, ``app.guarded``, ``app.datasets`` and
#: ``app`` itself are the base every layer may use.
ORDER = ["base", "model", "capture", "io", "render", "export", "batch", "demo", "views",
         "cli"]
BASE = {"app", "app.errors", "app.guarded", "app.datasets"}
APP = Path(app.__file__).resolve().parent


def _layer(module: str) -> str:
    if module in BASE:
        return "base"
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in ORDER else "base"


def _app_imports(path: Path, module: str) -> list[tuple[int, str]]:
    """(line, imported app module) of every import in ``path``, function-level ones too."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out = []
    pkg = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "app"]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = pkg.split(".")[: len(pkg.split(".")) - (node.level - 1)]
                base = ".".join(up + ([base] if base else []))
            if base.split(".")[0] == "app":
                out.append((node.lineno, base))
    return out


def _all_modules() -> list[tuple[str, Path]]:
    mods = []
    for path in sorted(APP.rglob("*.py")):
        rel = path.relative_to(APP.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods.append((".".join(parts), path))
    return mods


def test_imports_follow_the_layer_order():
    bad = []
    for module, path in _all_modules():
        mine = ORDER.index(_layer(module))
        for line, target in _app_imports(path, module):
            theirs = ORDER.index(_layer(target))
            if theirs > mine:
                bad.append(f"{path.relative_to(APP.parent)}:{line} ({_layer(module)}) imports "
                           f"{target} ({_layer(target)})")
    assert not bad, "imports against the layer order " + " < ".join(ORDER) + ":\n" + "\n".join(bad)


def test_every_app_module_has_a_layer():
    """A new top-level folder must be placed in the order before it can hold code."""
    top = {p.name for p in APP.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert top <= set(ORDER), f"folders not in the layer order: {sorted(top - set(ORDER))}"


#: The method's stages under app/model take the studio's output as data. These are the places
#: where a builder wires the studio in for speed or shares its head geometry (README, "Layout").
STUDIO_WIRING = {
    "app.model.viseme_space.training",     # reads the library's ground-truth dots directly
    "app.model.animation.animate",         # the mouth frame and lip seal geometry of the rig
    "app.model.animation.clip",            # the tongue pose of the rig
    "app.model.studio",
}


def test_method_stages_do_not_call_the_studio():
    bad = []
    for module, path in _all_modules():
        if not module.startswith("app.model.") or module.startswith("app.model.studio"):
            continue
        if module in STUDIO_WIRING:
            continue
        for line, target in _app_imports(path, module):
            if target.startswith("app.model.studio"):
                bad.append(f"{path.relative_to(APP.parent)}:{line} imports {target}")
    assert not bad, "method code calling the simulated studio:\n" + "\n".join(bad)
