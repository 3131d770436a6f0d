"""Guarded readers for files nobody here made: every failure is one :class:`InputFileError`.

Every reader of the program goes through these instead of ``open()``, ``json.loads`` and
``np.load``, so that hostile or damaged input gets a clear one-line error naming the file (and the
field or array) instead of a traceback, a hang or a memory explosion:

* :func:`check_regular` / :func:`read_regular_bytes`: only regular files are read. A FIFO, a
  device (``/dev/zero``, also through a symlink), a socket or a folder is refused at once; a FIFO
  is opened with ``O_NONBLOCK`` so that even a swap between the check and the open cannot block.
  Files larger than the reader's limit are refused before anything is read.
* :func:`parse_json` / :func:`read_json`: a size limit, a nesting limit (:data:`MAX_JSON_DEPTH`),
  integers of at most :data:`MAX_INT_DIGITS` digits, no NaN/Infinity and no float that overflows
  to infinity. The schema checks that follow (:func:`number`, :func:`integer`, :func:`string`,
  :func:`obj`, :func:`array`) name the field, its expected type and its allowed range.
* :class:`NpzReader`: an ``.npz`` archive whose every ``.npy`` header is checked before any array
  is allocated: dtype from an allowed list (never objects or structured types), shape, element
  count against the member's real size and a sane bound. Zip, zlib and header-parsing errors
  become an :class:`InputFileError` naming the file and the array. Pickles are never allowed.

This module depends on numpy only, so every layer may use it.
"""

from __future__ import annotations

import json
import math
import os
import stat
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from app.errors import InputFileError

#: Default size limit of a JSON document (bytes).
MAX_JSON_BYTES = 64 * 1024 * 1024
#: Deepest nesting of lists and objects a JSON document of ours may have.
MAX_JSON_DEPTH = 64
#: Longest integer literal (digits) accepted in JSON: int64 has 19 digits.
MAX_INT_DIGITS = 19
#: Default size limit of a text file (bytes).
MAX_TEXT_BYTES = 256 * 1024 * 1024
#: Default bound on the elements of one array in an ``.npz``.
MAX_ARRAY_ELEMENTS = 1 << 31
#: Default bound on the decompressed bytes of one array in an ``.npz``.
MAX_ARRAY_BYTES = 4 << 30

_MISSING = object()


# ------------------------------------------------------------------------------- plain files
def _kind_of(mode: int) -> str | None:
    """None for a regular file, else what it is (for the error message)."""
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a named pipe (FIFO)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def check_regular(path: str | Path, what: str = "a file", *, max_bytes: int | None = None,
                  missing: str = "no such file") -> os.stat_result:
    """Stat ``path`` (following symlinks) and refuse anything but a regular file of at most
    ``max_bytes``. Use it before handing a path to a library that opens the file itself."""
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise InputFileError(path, missing) from None
    except OSError as err:
        raise InputFileError(path, f"cannot be read ({err.strerror or err})") from None
    kind = _kind_of(st.st_mode)
    if kind is not None:
        raise InputFileError(path, f"this is {kind}, not {what}: give a regular file")
    if max_bytes is not None and st.st_size > max_bytes:
        raise InputFileError(path, f"too large for {what} ({_size(st.st_size)}; the limit is "
                                   f"{_size(max_bytes)})")
    return st


def _size(n: int) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError("unreachable")


def open_regular(path: str | Path, what: str = "a file", *, max_bytes: int | None = None,
                 missing: str = "no such file"):
    """Open a regular file for binary reading (never blocks on a FIFO); a file object."""
    path = Path(path)
    check_regular(path, what, max_bytes=max_bytes, missing=missing)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise InputFileError(path, missing) from None
    except OSError as err:
        raise InputFileError(path, f"cannot be read ({err.strerror or err})") from None
    try:
        st = os.fstat(fd)  # what was really opened (it may have been swapped since the check)
        kind = _kind_of(st.st_mode)
        if kind is not None:
            raise InputFileError(path, f"this is {kind}, not {what}: give a regular file")
        if max_bytes is not None and st.st_size > max_bytes:
            raise InputFileError(path, f"too large for {what} ({_size(st.st_size)})")
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_regular_bytes(path: str | Path, what: str = "a file", *,
                       max_bytes: int = MAX_TEXT_BYTES, missing: str = "no such file") -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` (see :func:`check_regular`)."""
    path = Path(path)
    with open_regular(path, what, max_bytes=max_bytes, missing=missing) as fh:
        try:
            data = fh.read(max_bytes + 1)
        except OSError as err:
            raise InputFileError(path, f"cannot be read ({err.strerror or err})") from None
    if len(data) > max_bytes:  # grew while we read it
        raise InputFileError(path, f"too large for {what} (more than {_size(max_bytes)})")
    return data


# ------------------------------------------------------------------------------- JSON
class _JsonLimit(ValueError):
    pass


def _int_parser(max_digits: int):
    def parse(text: str) -> int:
        if len(text.lstrip("-")) > max_digits:
            raise _JsonLimit(f"an integer of {len(text.lstrip('-'))} digits (at most "
                             f"{max_digits} are allowed)")
        return int(text)
    return parse


def _parse_float(text: str) -> float:
    v = float(text)
    if not math.isfinite(v):
        raise _JsonLimit(f"the number {text[:30]} is too large (it overflows to infinity)")
    return v


def _parse_constant(name: str):
    raise _JsonLimit(f"{name} is not valid JSON (numbers must be finite)")


def _too_deep(doc: Any, limit: int) -> bool:
    stack = [(doc, 1)]
    while stack:
        v, d = stack.pop()
        if isinstance(v, dict | list):
            if d > limit:
                return True
            stack.extend((x, d + 1) for x in (v.values() if isinstance(v, dict) else v))
    return False


def parse_json(raw: bytes | str, path: str | Path, *, max_depth: int = MAX_JSON_DEPTH,
               max_int_digits: int = MAX_INT_DIGITS) -> Any:
    """Parse JSON text with the limits of this module; InputFileError naming ``path``."""
    if isinstance(raw, bytes):
        if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
            raise InputFileError(path, "UTF-16 text: save the file as UTF-8")
        try:
            text = raw.decode("utf-8-sig")
        except UnicodeDecodeError as err:
            raise InputFileError(path, f"cannot read as JSON: not UTF-8 text (byte {err.start}):"
                                       f" a binary or damaged file",
                                 line=raw[:err.start].count(b"\n") + 1) from None
    else:
        text = raw
    if not text.strip():
        raise InputFileError(path, "the file is empty: expected JSON")
    try:
        doc = json.loads(text, parse_int=_int_parser(max_int_digits), parse_float=_parse_float,
                         parse_constant=_parse_constant)
    except json.JSONDecodeError as err:
        raise InputFileError(path, f"invalid JSON: {err.msg} (column {err.colno})",
                             line=err.lineno) from None
    except _JsonLimit as err:
        raise InputFileError(path, f"invalid JSON: {err}") from None
    except RecursionError:
        raise InputFileError(path, f"invalid JSON: lists or objects nested too deeply (at most "
                                   f"{max_depth} levels)") from None
    if _too_deep(doc, max_depth):
        raise InputFileError(path, f"invalid JSON: lists or objects nested more than "
                                   f"{max_depth} levels deep")
    return doc


def read_json(path: str | Path, what: str = "a JSON file", *, max_bytes: int = MAX_JSON_BYTES,
              max_depth: int = MAX_JSON_DEPTH, missing: str = "no such file") -> Any:
    """Read and parse a JSON file (regular files only, size and nesting limits)."""
    raw = read_regular_bytes(path, what, max_bytes=max_bytes, missing=missing)
    return parse_json(raw, path, max_depth=max_depth)


# ------------------------------------------------------------------------------- schema checks
def _field(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def _type_name(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, int | float):
        return "a number"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, list):
        return "a list"
    if isinstance(v, dict):
        return "an object"
    return type(v).__name__


def _absent(path: str | Path, field: str, default: Any) -> Any:
    """The value of a field that is not there: ``default``, or an error when it is required."""
    if default is _MISSING:
        raise InputFileError(path, "missing", field=field)
    return default


def number(d: dict, name: str, path: str | Path, *, lo: float, hi: float,
           default: Any = _MISSING, prefix: str = "", lo_open: bool = False,
           hi_open: bool = False, unit: str = "") -> float:
    """``d[name]`` as a finite float in [lo, hi] (open ends with ``lo_open``/``hi_open``)."""
    f = _field(prefix, name)
    if name not in d:
        return _absent(path, f, default)
    v = d[name]
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise InputFileError(path, f"expected a number, got {_type_name(v)}", field=f)
    try:
        x = float(v)
    except OverflowError:
        x = math.inf
    u = f" {unit}" if unit else ""
    if not math.isfinite(x) or x < lo or x > hi or (lo_open and x == lo) or (hi_open and x == hi):
        rng = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
        raise InputFileError(path, f"{v!r:.40}{u} is out of range: expected a number in {rng}{u}",
                             field=f)
    return x


def integer(d: dict, name: str, path: str | Path, *, lo: int, hi: int, default: Any = _MISSING,
            prefix: str = "") -> int:
    """``d[name]`` as an int in [lo, hi]; a float with an integral value is accepted."""
    f = _field(prefix, name)
    if name not in d:
        return _absent(path, f, default)
    v = d[name]
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise InputFileError(path, f"expected a whole number, got {_type_name(v)}", field=f)
    if isinstance(v, float) and not (math.isfinite(v) and v == int(v)):
        raise InputFileError(path, f"expected a whole number, got {v!r}", field=f)
    if not lo <= v <= hi:
        raise InputFileError(path, f"{v!r:.40} is out of range: expected a whole number in "
                                   f"[{lo}, {hi}]", field=f)
    return int(v)


def string(d: dict, name: str, path: str | Path, *, default: Any = _MISSING, prefix: str = "",
           max_len: int = 10_000, choices: tuple[str, ...] | None = None) -> str:
    """``d[name]`` as a string of at most ``max_len`` characters (one of ``choices``)."""
    f = _field(prefix, name)
    if name not in d:
        return _absent(path, f, default)
    v = d[name]
    if not isinstance(v, str):
        raise InputFileError(path, f"expected a string, got {_type_name(v)}", field=f)
    if len(v) > max_len:
        raise InputFileError(path, f"a string of {len(v)} characters (at most {max_len})",
                             field=f)
    if choices is not None and v not in choices:
        raise InputFileError(path, f"{v!r:.60} is not one of {', '.join(choices)}", field=f)
    return v


def obj(d: dict, name: str, path: str | Path, *, default: Any = _MISSING,
        prefix: str = "") -> dict:
    """``d[name]`` as a JSON object."""
    f = _field(prefix, name)
    if name not in d:
        return _absent(path, f, default)
    v = d[name]
    if not isinstance(v, dict):
        raise InputFileError(path, f"expected an object, got {_type_name(v)}", field=f)
    return v


def array(d: dict, name: str, path: str | Path, *, default: Any = _MISSING, prefix: str = "",
          min_len: int = 0, max_len: int = 10_000_000) -> list:
    """``d[name]`` as a JSON list of ``min_len``..``max_len`` items."""
    f = _field(prefix, name)
    if name not in d:
        return _absent(path, f, default)
    v = d[name]
    if not isinstance(v, list):
        raise InputFileError(path, f"expected a list, got {_type_name(v)}", field=f)
    if not min_len <= len(v) <= max_len:
        want = f"{min_len}" if min_len == max_len else f"{min_len} to {max_len}"
        raise InputFileError(path, f"expected {want} items, got {len(v)}", field=f)
    return v


def numbers(v: Any, path: str | Path, field: str, *, lo: float, hi: float,
            length: int | None = None) -> list[float]:
    """A JSON list of finite numbers in [lo, hi] (of ``length`` items) as floats."""
    if not isinstance(v, list) or (length is not None and len(v) != length):
        want = f"a list of {length} numbers" if length is not None else "a list of numbers"
        raise InputFileError(path, f"expected {want}, got {_type_name(v)}"
                             + (f" of {len(v)} items" if isinstance(v, list) else ""),
                             field=field)
    out = []
    for i, x in enumerate(v):
        if isinstance(x, bool) or not isinstance(x, int | float):
            raise InputFileError(path, f"item {i} is {_type_name(x)}, not a number", field=field)
        try:
            f = float(x)
        except OverflowError:
            f = math.inf
        if not (math.isfinite(f) and lo <= f <= hi):
            raise InputFileError(path, f"item {i} ({x!r:.30}) is out of range [{lo:g}, {hi:g}]",
                                 field=field)
        out.append(f)
    return out


# ------------------------------------------------------------------------------- .npz
ALLOWED_KINDS = "biufcUS"


class NpzReader:
    """A checked, read-only view of an ``.npz`` archive (use as a context manager)::

        with NpzReader(path, "a template file") as z:
            names = z.files                       # array names, without ".npy"
            v = z.get("vertices", kinds="f", ndim=2)

    Opening checks that ``path`` is a regular file of at most ``max_bytes`` and a readable zip.
    :meth:`get` checks the array's ``.npy`` header (dtype kind in ``kinds`` and never objects or
    structured types; ``ndim``; element count at most ``max_elements``; data size equal to what
    the member really holds) before allocating, and turns every decoder error into an
    :class:`InputFileError` naming the file and the array.
    """

    def __init__(self, path: str | Path, what: str = "an .npz archive", *,
                 max_bytes: int = 8 << 30, max_elements: int = MAX_ARRAY_ELEMENTS,
                 max_array_bytes: int = MAX_ARRAY_BYTES):
        self.path = Path(path)
        self.what = what
        self.max_elements = max_elements
        self.max_array_bytes = max_array_bytes
        self._fh = open_regular(self.path, what, max_bytes=max_bytes)
        try:
            head = self._fh.read(4)
            if not head:
                raise InputFileError(self.path, f"the file is empty: expected {what}")
            if head.startswith(b"\x93NUM"):
                raise InputFileError(self.path, f"a single .npy array, not {what} (.npz)")
            if head != b"PK\x03\x04" and head != b"PK\x05\x06":
                raise InputFileError(self.path, f"not {what}: not an .npz (zip) archive")
            self._fh.seek(0)
            try:
                self._zip = zipfile.ZipFile(self._fh)
                infos = self._zip.infolist()
            except Exception as err:  # BadZipFile, OSError, ValueError, struct errors ...
                raise InputFileError(self.path, f"truncated or damaged .npz archive "
                                                f"({_why(err)})") from None
            self._members: dict[str, zipfile.ZipInfo] = {}
            for info in infos:
                if info.filename.endswith(".npy"):
                    self._members.setdefault(info.filename[:-4], info)
        except BaseException:
            self._fh.close()
            raise

    # -------------------------------------------------------------- container protocol
    def __enter__(self) -> NpzReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        try:
            self._zip.close()
        finally:
            self._fh.close()

    @property
    def files(self) -> list[str]:
        """Array names in archive order (without ``.npy``)."""
        return list(self._members)

    def __contains__(self, name: object) -> bool:
        return name in self._members

    def __iter__(self) -> Iterator[str]:
        return iter(self._members)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.get(name)

    # -------------------------------------------------------------- arrays
    def header(self, name: str, field: str | None = None) -> tuple[np.dtype, tuple[int, ...]]:
        """(dtype, shape) of array ``name`` from its header, checked, without reading data."""
        return self._open(name, field or name, read=False)[:2]

    def get(self, name: str, *, kinds: str = ALLOWED_KINDS, ndim: int | tuple[int, ...] | None = None,
            shape: tuple[int | None, ...] | None = None, field: str | None = None,
            finite: bool = False) -> np.ndarray:
        """Array ``name``, checked as described in the class docstring.

        ``kinds``: allowed dtype kinds (``"f"`` float, ``"iu"`` integers, ``"U"`` text ...);
        ``ndim``: allowed number(s) of axes; ``shape``: a size per axis (None: any);
        ``finite``: refuse NaN and infinity in float arrays. ``field`` names it in errors.
        """
        f = field or name
        dtype, shp, arr = self._open(name, f, read=True)
        if dtype.kind not in kinds:
            raise InputFileError(self.path, f"dtype {dtype} where {_kinds_text(kinds)} is "
                                            f"required", field=f)
        if ndim is not None:
            allowed = (ndim,) if isinstance(ndim, int) else tuple(ndim)
            if len(shp) not in allowed:
                raise InputFileError(self.path, f"shape {shp}: expected "
                                                f"{' or '.join(map(str, allowed))} axes", field=f)
        if shape is not None:
            if len(shp) != len(shape) or any(w is not None and w != g for w, g in zip(shape, shp)):
                want = "(" + ", ".join("n" if w is None else str(w) for w in shape) + ")"
                raise InputFileError(self.path, f"shape {shp} where {want} is required", field=f)
        if finite and arr.dtype.kind in "fc" and not np.all(np.isfinite(arr)):
            raise InputFileError(self.path, "contains NaN or infinite values", field=f)
        return arr

    def _open(self, name: str, f: str, *, read: bool):
        info = self._members.get(name)
        if info is None:
            raise InputFileError(self.path, "missing array", field=f)
        if info.flag_bits & 0x1:
            raise InputFileError(self.path, "encrypted array member", field=f)
        try:
            with self._zip.open(info) as fh:
                version = np.lib.format.read_magic(fh)
                if version == (1, 0):
                    shp, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
                elif version in ((2, 0), (3, 0)):
                    shp, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
                else:
                    raise ValueError(f"unknown .npy version {version}")
                offset = fh.tell()
                problem = self._header_problem(dtype, shp, info.file_size - offset)
                if problem:
                    raise InputFileError(self.path, problem, field=f)
                if not read:
                    return dtype, tuple(shp), None
                count = math.prod(shp)
                data = fh.read(count * dtype.itemsize)
                if len(data) != count * dtype.itemsize:
                    raise EOFError("array data ends early")
        except InputFileError:
            raise
        except Exception as err:  # zlib.error, BadZipFile (CRC), EOFError, tokenizer errors ...
            raise InputFileError(self.path, f"damaged array data ({_why(err)})", field=f) from None
        arr = np.frombuffer(bytearray(data), dtype=dtype)
        arr = arr.reshape(shp[::-1]).transpose() if fortran else arr.reshape(shp)
        return dtype, tuple(shp), arr

    def _header_problem(self, dtype: np.dtype, shp: tuple, available: int) -> str | None:
        if dtype.hasobject:
            return "holds Python objects (it would need pickle, which is never allowed)"
        if dtype.names is not None or dtype.subdtype is not None:
            return f"a structured dtype ({dtype}), not a plain array"
        if dtype.kind not in ALLOWED_KINDS:
            return f"dtype {dtype} cannot be read (allowed: {_kinds_text(ALLOWED_KINDS)})"
        if dtype.itemsize == 0:
            return f"dtype {dtype} has no size"
        if not isinstance(shp, tuple) or not all(type(s) is int and s >= 0 for s in shp):
            return f"the header declares an invalid shape {shp!r}"
        if len(shp) > 32:
            return f"the header declares {len(shp)} axes"
        count = math.prod(shp)
        if count > self.max_elements or count * dtype.itemsize > self.max_array_bytes:
            return (f"the header declares {count} elements of {dtype.itemsize} bytes, more than "
                    f"this reader accepts ({self.max_elements} elements, "
                    f"{_size(self.max_array_bytes)})")
        if count * dtype.itemsize != available:
            return (f"the header declares {count} elements ({count * dtype.itemsize} bytes) but "
                    f"the archive holds {max(available, 0)} bytes of data: truncated or damaged")
        return None


def _kinds_text(kinds: str) -> str:
    names = {"b": "bool", "i": "int", "u": "unsigned int", "f": "float", "c": "complex",
             "U": "text", "S": "bytes"}
    return " or ".join(names.get(k, k) for k in kinds)


def _why(err: BaseException) -> str:
    text = str(err).splitlines()[0] if str(err) else ""
    return f"{type(err).__name__}: {text[:120]}" if text else type(err).__name__


def json_text_array(z: NpzReader, name: str, field: str | None = None,
                    max_depth: int = MAX_JSON_DEPTH) -> Any:
    """A 0-d (or 1-element) text array of ``z`` parsed as JSON with the limits above."""
    a = z.get(name, kinds="U", field=field)
    if a.size != 1:
        raise InputFileError(z.path, f"expected one JSON string, got shape {a.shape}",
                             field=field or name)
    text = str(a.reshape(())[()])
    try:
        return parse_json(text, z.path, max_depth=max_depth)
    except InputFileError as err:
        raise InputFileError(z.path, err.problem, field=field or name) from None


# ------------------------------------------------------------------------------- streamed text
def iter_text_lines(path: str | Path, what: str = "a text file", *,
                    max_bytes: int = MAX_TEXT_BYTES, check_head=None) -> Iterator[tuple[int, str]]:
    """(line number from 1, text without the line end) of a UTF-8 (or UTF-16 with a byte order
    mark) text file, read line by line: the file is never held in memory whole.

    Lines end at ``\\n``, ``\\r\\n`` or a lone ``\\r``; a UTF-8 byte order mark is dropped.
    ``check_head(head: bytes) -> str | None`` sees the first bytes (up to 8 KiB) before any
    line is given out and names why the file is not ``what`` (a binary format ...). A file without any
    non-blank text is refused as empty. Every problem is an :class:`InputFileError`.
    """
    path = Path(path)
    with open_regular(path, what, max_bytes=max_bytes) as fh:
        try:
            head = fh.peek(8192)[:8192]
        except OSError as err:
            raise InputFileError(path, f"cannot be read ({err.strerror or err})") from None
        if check_head is not None:
            problem = check_head(head)
            if problem:
                raise InputFileError(path, problem)
        if head.startswith((b"\xff\xfe", b"\xfe\xff")):  # UTF-16: rare, decoded whole
            yield from _utf16_lines(path, fh, max_bytes)
            return
        number, offset, seen_text = 0, 0, False
        try:
            for raw in fh:
                if number == 0 and raw.startswith(b"\xef\xbb\xbf"):
                    raw, offset = raw[3:], 3
                body = raw[:-1] if raw.endswith(b"\n") else raw
                pieces = body.split(b"\r") if b"\r" in body else (body,)
                if len(pieces) > 1 and not pieces[-1]:
                    pieces = pieces[:-1]  # "\r\n"
                for piece in pieces:
                    number += 1
                    try:
                        text = piece.decode("utf-8")
                    except UnicodeDecodeError as err:
                        raise InputFileError(
                            path, f"not UTF-8 text (byte {offset + err.start}): a binary file, "
                                  f"or text in another encoding; save it as UTF-8",
                            line=number) from None
                    offset += len(piece) + 1
                    if not seen_text and text.strip():
                        seen_text = True
                    yield number, text
                if len(pieces) > 1 and raw.endswith(b"\r\n"):
                    offset += 1
        except OSError as err:
            raise InputFileError(path, f"cannot be read ({err.strerror or err})") from None
        if not seen_text:
            raise InputFileError(path, f"the file is empty{' (0 bytes)' if not offset else ''}:"
                                       f" expected {what}")


def _utf16_lines(path: Path, fh, max_bytes: int) -> Iterator[tuple[int, str]]:
    raw = fh.read(max_bytes + 1)
    try:
        text = raw.decode("utf-16")
    except UnicodeDecodeError as err:
        raise InputFileError(path, f"damaged UTF-16 text (byte {err.start})") from None
    del raw
    if not text.strip():
        raise InputFileError(path, "the file is empty: expected text")
    for i, line in enumerate(text.splitlines()):
        yield i + 1, line
