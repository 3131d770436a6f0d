"""A small helper to assemble a glTF 2.0 binary (GLB) with pygltflib: one buffer, tightly packed
buffer views aligned to 4 bytes, accessors with the ``min``/``max`` the specification asks for.

Shapes: positions ``(n, 3)``, texture coordinates ``(n, 2)``, indices ``(k, 3)``, animation
inputs ``(T,)`` and outputs ``(T, c)``; arrays are converted to the glTF component type here.
"""

from __future__ import annotations

import io

import numpy as np
import pygltflib as gl

from app.model.common.normals import batch_vertex_normals, vertex_normals  # noqa: F401

ARRAY_BUFFER = 34962
ELEMENT_ARRAY_BUFFER = 34963

_COMPONENT = {np.dtype(np.float32): gl.FLOAT, np.dtype(np.uint32): gl.UNSIGNED_INT,
              np.dtype(np.uint16): gl.UNSIGNED_SHORT, np.dtype(np.uint8): gl.UNSIGNED_BYTE}
_WIDTH = {gl.SCALAR: 1, gl.VEC2: 2, gl.VEC3: 3, gl.VEC4: 4}


class GlbBuilder:
    """Collects buffer data and glTF objects; :meth:`to_bytes` packs the GLB."""

    def __init__(self, generator: str = "Viseme Studio"):
        self.gltf = gl.GLTF2(asset=gl.Asset(version="2.0", generator=generator))
        self._chunks: list[bytes] = []
        self._size = 0

    # ------------------------------------------------------------------ buffer
    def _view(self, data: bytes, target: int | None = None) -> int:
        pad = (-self._size) % 4
        if pad:
            self._chunks.append(b"\0" * pad)
            self._size += pad
        view = gl.BufferView(buffer=0, byteOffset=self._size, byteLength=len(data))
        if target is not None:
            view.target = target
        self._chunks.append(bytes(data))
        self._size += len(data)
        self.gltf.bufferViews.append(view)
        return len(self.gltf.bufferViews) - 1

    def accessor(self, array: np.ndarray, kind: str, *, target: int | None = None,
                 minmax: bool = False, name: str | None = None) -> int:
        """An accessor over ``array`` ((count,) or (count, width)), stored in its dtype
        (float32, uint32, uint16 or uint8)."""
        a = np.ascontiguousarray(array)
        if a.dtype not in _COMPONENT:
            raise TypeError(f"unsupported component type {a.dtype}")
        width = _WIDTH[kind]
        count = a.shape[0] if a.ndim > 1 or width == 1 else a.size // width
        acc = gl.Accessor(bufferView=self._view(a.tobytes(), target), byteOffset=0,
                          componentType=_COMPONENT[a.dtype], count=int(count), type=kind,
                          name=name)
        if minmax:
            flat = a.reshape(count, width)
            acc.min = [_num(x) for x in flat.min(axis=0)]
            acc.max = [_num(x) for x in flat.max(axis=0)]
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1

    def sparse_accessor(self, count: int, kind: str, indices: np.ndarray, values: np.ndarray,
                        *, name: str | None = None) -> int:
        """A float accessor of ``count`` elements that are zero except at ``indices``
        (strictly increasing element indices) where they are ``values`` ((k,) or (k, width));
        no base buffer view, so the zeros cost nothing."""
        idx = np.ascontiguousarray(indices, dtype=np.uint32)
        val = np.ascontiguousarray(values, dtype=np.float32)
        sparse = gl.Sparse(
            count=int(idx.size),
            indices=gl.AccessorSparseIndices(bufferView=self._view(idx.tobytes()), byteOffset=0,
                                             componentType=gl.UNSIGNED_INT),
            values=gl.AccessorSparseValues(bufferView=self._view(val.tobytes()), byteOffset=0))
        acc = gl.Accessor(componentType=gl.FLOAT, count=int(count), type=kind, sparse=sparse,
                          name=name)
        acc.byteOffset = None
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1

    def png_image(self, rgb: np.ndarray, name: str) -> int:
        """An embedded PNG image of ``rgb`` (h, w, 3) uint8 (row 0 at the top)."""
        from PIL import Image

        buf = io.BytesIO()
        Image.fromarray(np.asarray(rgb, dtype=np.uint8), "RGB").save(buf, format="PNG")
        self.gltf.images.append(gl.Image(bufferView=self._view(buf.getvalue()),
                                         mimeType="image/png", name=name))
        return len(self.gltf.images) - 1

    # ------------------------------------------------------------------ objects
    def add(self, collection: str, obj) -> int:
        items = getattr(self.gltf, collection)
        items.append(obj)
        return len(items) - 1

    def to_bytes(self) -> bytes:
        blob = b"".join(self._chunks)
        blob += b"\0" * ((-len(blob)) % 4)
        self.gltf.buffers = [gl.Buffer(byteLength=len(blob))]
        self.gltf.set_binary_blob(blob)
        return b"".join(self.gltf.save_to_bytes())


def _num(x) -> float | int:
    return int(x) if np.issubdtype(type(x), np.integer) else float(x)
