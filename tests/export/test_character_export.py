"""A character's head exported as OBJ (+ MTL + PNG) and GLB; the GLB passes the Khronos
glTF-Validator when it is installed (scripts/setup.sh)."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pygltflib
import pytest

from app.errors import UserError
from app.export.character import export_character

REPO = Path(__file__).resolve().parents[2]
VALIDATOR = REPO / ".tools" / "gltf-validator" / "node_modules" / "gltf-validator"


def test_obj_keeps_the_skin_vertex_order(template, tmp_path):
    obj, mtl, png = export_character(template, tmp_path / "head.obj")
    lines = obj.read_text().splitlines()
    v = np.array([[float(x) for x in ln.split()[1:]] for ln in lines if ln.startswith("v ")])
    n_parts = sum(p.vertices.shape[0] for p in template.parts.values())
    assert v.shape == (template.n_vertices + n_parts, 3)
    assert np.allclose(v[: template.n_vertices], template.vertices, atol=1e-4)
    assert sum(ln.startswith("vt ") for ln in lines) == template.n_vertices
    assert "map_Kd head_texture.png" in mtl.read_text()
    assert png.stat().st_size > 1000
    with pytest.raises(UserError, match=r"\.obj .* or \.glb"):
        export_character(template, tmp_path / "head.fbx")


def test_glb_in_metres_with_every_part(template, tmp_path):
    (path,) = export_character(template, tmp_path / "head.glb", name="ada")
    g = pygltflib.GLTF2().load(str(path))
    assert [m.name for m in g.meshes] == ["skin", *template.parts]
    acc = g.accessors[g.meshes[0].primitives[0].attributes.POSITION]
    assert acc.count == template.n_vertices
    assert np.allclose(acc.max, template.vertices.max(axis=0) / 1000.0, atol=1e-6)
    assert g.nodes[g.scenes[0].nodes[0]].name == "ada" and len(g.images) == 1


@pytest.mark.skipif(shutil.which("node") is None or not VALIDATOR.is_dir(),
                    reason="Khronos glTF-Validator not installed (run scripts/setup.sh)")
def test_glb_passes_the_khronos_validator(template, tmp_path):
    (path,) = export_character(template, tmp_path / "head.glb")
    out = subprocess.run(["node", str(REPO / "scripts" / "gltf_validate.js"), str(path)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode in (0, 1), out.stderr
    (rep,) = json.loads(out.stdout)
    assert rep["issues"]["numErrors"] == 0, rep["issues"]["messages"][:5]
    assert rep["issues"]["numWarnings"] == 0, rep["issues"]["messages"][:5]
    assert rep["info"]["hasTextures"]
