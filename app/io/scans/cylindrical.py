"""Reading and writing cylindrical scans (see ``docs/recording-format.md``, "Cylindrical scans").

Two interchangeable forms:

- ``name.scan.npz`` (any ``.npz``): arrays ``radius`` (H, W) float32 mm with NaN = no data,
  ``texture`` (H, W, 3) uint8 RGB, and ``header`` (a JSON string) with ``format``, ``version``,
  ``angle0``, ``angle_step`` (rad), ``height0``, ``height_step`` (mm), ``axis_x``, ``axis_z`` (mm)
  and ``meta``. Written with fixed zip timestamps, so equal scans give equal bytes.
- a folder with ``scan.json`` (the same header plus ``range_unit_mm``), ``range.png`` (16-bit
  grey, radius / range_unit_mm, 0 = no data) and ``texture.png`` (8-bit RGB) - the classic
  "range image + texture image" pair that scanner software exports and image tools can open.

Both are written atomically (temporary name in the same folder, then rename) and validated on
load: problems raise :class:`app.errors.InputFileError` naming the file and field.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import cv2
import numpy as np

from app.capture.recording import write_npz_deterministic
from app.errors import InputFileError, read_json_file
from app.model.remesh.scan import CylindricalScan

FORMAT = "viseme-studio-cylindrical-scan"
VERSION = 1
RANGE_UNIT_MM = 0.01  # default unit of range.png: 10 micrometres, up to 655 mm

_GRID_FIELDS = ("angle0", "angle_step", "height0", "height_step", "axis_x", "axis_z")


def _header(scan: CylindricalScan) -> dict:
    h = {"format": FORMAT, "version": VERSION, "units": "mm",
         "axes": "x: person's left, y: up, z: forward; scanner axis vertical through (axis_x, "
                 "axis_z); column j at angle0 + j*angle_step (0 = +z, +pi/2 = +x); row i at "
                 "y = height0 - i*height_step",
         "height": scan.shape[0], "width": scan.shape[1]}
    for f in _GRID_FIELDS:
        h[f] = float(getattr(scan, f))
    h["meta"] = scan.meta
    return h


#: field -> (lo, hi, lo_open): the plausible range of each grid field (rad, mm)
_GRID_BOUNDS = {"angle0": (-4 * np.pi, 4 * np.pi, False), "angle_step": (0.0, np.pi, True),
                "height0": (-1e4, 1e4, False), "height_step": (0.0, 100.0, True),
                "axis_x": (-1e4, 1e4, False), "axis_z": (-1e4, 1e4, False)}
#: The largest radius a scan may hold (mm).
MAX_RADIUS_MM = 5000.0
#: The largest scan grid side (samples).
MAX_GRID_SIDE = 65536


def _parse_header(h, path: Path) -> dict:
    from app.guarded import integer, number, string

    if not isinstance(h, dict):
        raise InputFileError(path, "header is not a JSON object", field="header")
    fmt = h.get("format")
    if fmt != FORMAT:
        raise InputFileError(path, f"not a cylindrical scan (format {str(fmt)[:60]!r}, expected "
                                   f"{FORMAT!r})", field="format")
    ver = h.get("version")
    if type(ver) is not int or ver > VERSION or ver < 1:
        raise InputFileError(path, f"unsupported version {ver!r:.20} (this program reads "
                             f"up to {VERSION})", field="version")
    out = {}
    for f in _GRID_FIELDS:
        lo, hi, lo_open = _GRID_BOUNDS[f]
        out[f] = number(h, f, path, lo=lo, hi=hi, lo_open=lo_open,
                        unit="rad" if f.startswith("angle") else "mm")
    for f in ("height", "width"):
        if f in h:
            out[f] = integer(h, f, path, lo=1, hi=MAX_GRID_SIDE)
    string(h, "units", path, default="mm", choices=("mm",))
    meta = h.get("meta", {})
    if not isinstance(meta, dict):
        raise InputFileError(path, "expected a JSON object", field="meta")
    out["meta"] = meta
    return out


def _check_arrays(radius: np.ndarray, texture: np.ndarray, h: dict, path: Path) -> None:
    if radius.ndim != 2 or min(radius.shape) < 2:
        raise InputFileError(path, f"expected a 2-D range image of at least 2 x 2, got shape "
                                   f"{radius.shape}", field="radius")
    if texture.shape != radius.shape + (3,):
        raise InputFileError(path, f"texture shape {texture.shape} does not match the range "
                             f"image {radius.shape} (expected {radius.shape + (3,)})",
                             field="texture")
    for f, axis in (("height", 0), ("width", 1)):
        if f in h and h[f] != radius.shape[axis]:
            raise InputFileError(path, f"header says {h[f]} but the range image has "
                                 f"{radius.shape[axis]}", field=f)
    ok = np.isfinite(radius)
    if np.any(np.isinf(radius)) or np.any(radius[ok] < 0) or np.any(radius[ok] > MAX_RADIUS_MM):
        raise InputFileError(path, f"radius must be 0 to {MAX_RADIUS_MM:g} mm, or NaN (no data)",
                             field="radius")
    if not np.any(ok & (radius > 0)):
        raise InputFileError(path, "the scan holds no range data at all (every sample is empty)",
                             field="radius")
    if radius.shape[1] * h["angle_step"] > 2 * np.pi + 1e-6:
        raise InputFileError(path, f"{radius.shape[1]} columns of {h['angle_step']} rad "
                                 "cover more than 360 degrees", field="angle_step")


# --------------------------------------------------------------------------------------- save
def save_scan(scan: CylindricalScan, path: str | Path) -> Path:
    """Write ``scan`` to ``path``: ``.npz`` file, or (any other name) a folder of range/texture PNGs."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".npz":
        tmp = path.parent / f".{path.name}.tmp-{os.getpid()}"
        try:
            write_npz_deterministic(tmp, {
                "radius": scan.radius.astype(np.float32),
                "texture": scan.texture.astype(np.uint8),
                "header": np.array(json.dumps(_header(scan), sort_keys=True)),
            })
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        return path
    if path.exists() and (not path.is_dir() or (any(path.iterdir())
                                                and not (path / "scan.json").exists())):
        raise InputFileError(path, "exists and is not a scan folder; refusing to replace it")
    tmp = path.parent / f".{path.name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        r = scan.radius.astype(np.float64) / RANGE_UNIT_MM
        raw = np.clip(np.rint(np.nan_to_num(r, nan=0.0)), 0, 65535).astype(np.uint16)
        raw[np.isfinite(r) & (raw == 0)] = 1
        if not cv2.imwrite(str(tmp / "range.png"), raw):
            raise OSError(f"could not write {tmp / 'range.png'}")
        cv2.imwrite(str(tmp / "texture.png"), cv2.cvtColor(scan.texture, cv2.COLOR_RGB2BGR))
        h = _header(scan)
        h["range_unit_mm"] = RANGE_UNIT_MM
        (tmp / "scan.json").write_text(json.dumps(h, indent=1, sort_keys=True) + "\n",
                                       encoding="utf-8")
        if path.exists():
            old = path.parent / f".{path.name}.old-{os.getpid()}"
            os.replace(path, old)
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return path


# --------------------------------------------------------------------------------------- load
def load_scan(path: str | Path) -> CylindricalScan:
    """Read a scan written by :func:`save_scan` (``.npz`` file or folder); validates everything."""
    path = Path(path)
    if path.is_dir():
        return _load_folder(path)
    if not path.exists():
        raise InputFileError(path, "no such file or folder")
    from app.guarded import NpzReader, json_text_array

    with NpzReader(path, "a cylindrical scan (.npz)") as z:
        for name in ("header", "radius", "texture"):
            if name not in z:
                raise InputFileError(path, "missing array (is this a cylindrical scan?)",
                                     field=name)
        hdr = json_text_array(z, "header")
        h = _parse_header(hdr, path)
        radius = z.get("radius", kinds="f", ndim=2)
        texture = z.get("texture", kinds="u", ndim=3)
    if radius.dtype.kind != "f":
        raise InputFileError(path, f"expected floating-point mm, got {radius.dtype}", field="radius")
    if texture.dtype != np.uint8:
        raise InputFileError(path, f"expected uint8 RGB, got {texture.dtype}", field="texture")
    _check_arrays(radius, texture, h, path)
    return _make(radius, texture, h)


def _load_folder(folder: Path) -> CylindricalScan:
    jpath = folder / "scan.json"
    hdr = read_json_file(jpath, missing="missing: a scan folder needs scan.json, range.png and "
                                        "texture.png")
    from app.capture.recording import _read_png
    from app.guarded import number

    h = _parse_header(hdr, jpath)
    unit = number(hdr, "range_unit_mm", jpath, lo=1e-4, hi=10.0, default=RANGE_UNIT_MM,
                  unit="mm")
    rpath, tpath = folder / "range.png", folder / "texture.png"
    size = (h["width"], h["height"]) if "width" in h and "height" in h else None
    raw = _read_png(rpath, size, "a 16-bit range image", size_source="scan.json says",
                    missing="missing or not a readable PNG image")
    if raw.ndim != 2 or raw.dtype != np.uint16:
        raise InputFileError(rpath, f"expected a 16-bit grey image, got {raw.dtype} with shape "
                             f"{raw.shape}")
    tex = _read_png(tpath, (raw.shape[1], raw.shape[0]), "an 8-bit RGB texture",
                    size_source="range.png is", missing="missing or not a readable PNG image")
    if tex.dtype != np.uint8 or tex.ndim != 3 or tex.shape[2] not in (3, 4):
        raise InputFileError(tpath, f"expected an 8-bit RGB image, got {tex.dtype} with shape "
                                    f"{tex.shape}")
    tex = cv2.cvtColor(tex, cv2.COLOR_BGR2RGB if tex.shape[2] == 3 else cv2.COLOR_BGRA2RGB)
    radius = np.where(raw > 0, raw.astype(np.float64) * float(unit), np.nan).astype(np.float32)
    if tex.shape != radius.shape + (3,):
        raise InputFileError(tpath, f"texture is {tex.shape[1]}x{tex.shape[0]} but range.png is "
                             f"{radius.shape[1]}x{radius.shape[0]}")
    _check_arrays(radius, tex, h, jpath)
    return _make(radius, tex, h)


def _make(radius: np.ndarray, texture: np.ndarray, h: dict) -> CylindricalScan:
    return CylindricalScan(radius=radius.astype(np.float32), texture=texture.astype(np.uint8),
                           angle0=h["angle0"], angle_step=h["angle_step"], height0=h["height0"],
                           height_step=h["height_step"], axis_x=h["axis_x"], axis_z=h["axis_z"],
                           meta=h["meta"])


def save_scan_preview(scan: CylindricalScan, path: str | Path) -> Path:
    """A PNG for people: the texture above a shaded rendering of the range image (grey = no data)."""
    r = scan.radius.astype(np.float64)
    ok = np.isfinite(r)
    shade = np.full(r.shape, 90.0)
    if np.any(ok):
        gy, gx = np.gradient(np.where(ok, r, np.nanmedian(r)))
        lam = np.clip(0.6 - 0.35 * gx / scan.angle_step / max(np.nanmedian(r), 1e-6)
                      + 0.35 * gy / scan.height_step, 0, 1)
        shade = np.where(ok, 40 + 215 * lam, 90.0)
    shade_rgb = np.repeat(shade[:, :, None], 3, axis=2)
    shade_rgb[~ok] = (60, 20, 60)
    img = np.concatenate([scan.texture.astype(np.float64), shade_rgb], axis=0)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_RGB2BGR))
    return path
