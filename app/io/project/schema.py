"""The project store's data model: constants, keys, JSON values, arrays and their schemas.

Part of the project document (:mod:`app.io.project.document` is the public face): what a key, a value and
an array may be (:func:`normalise_value`, :func:`array_digest`), the registries of schemas that
later stages add (:func:`register_array_schema`, :func:`register_value_schema`) and the format
constants of ``project.json``.
"""

from __future__ import annotations

import fnmatch
import hashlib
import math
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

FORMAT_ID = "viseme-studio-project"
SCHEMA_VERSION = 1
PROJECT_SUFFIX = ".vsproj"
AUTOSAVE_SUFFIX = ".autosave"
MANIFEST_NAME = "project.json"
ARRAYS_DIR = "arrays"
ARRAY_MEMBER = "array"  # the one name inside every .npz of a project

#: ``MIGRATIONS[v](doc) -> doc`` upgrades the parsed ``project.json`` of schema ``v`` to ``v + 1``
#: (the loader sets ``schema_version`` itself). Register one whenever SCHEMA_VERSION goes up.
MIGRATIONS: dict[int, Callable[[dict], dict]] = {}

#: Allowed numpy dtype kinds for arrays (no objects, no structured or datetime types).
ARRAY_KINDS = "biufcUS"

#: Array file names of a project (fullmatch only: ``$`` would let a trailing newline through).
_ARRAY_FILE_RE = re.compile(r"[A-Za-z0-9_.-]*-[0-9a-f]{12}\.npz")
_SHA1_RE = re.compile(r"^[0-9a-f]{40}$")
_MAX_KEY_LEN = 200
#: The longest integer a value may hold (decimal digits; Python refuses to print 4300 or more).
MAX_INT_DIGITS = 4000
_MAX_INT_BITS = int(MAX_INT_DIGITS * 3.3219)


# ----------------------------------------------------------------------------------- schemas
@dataclass(frozen=True)
class ArraySchema:
    """What an array under matching keys must look like.

    ``dtypes``: allowed dtypes (anything ``np.dtype()`` accepts), or None for any.
    ``shape``: one entry per axis, an int for a fixed size or None for any size; None for any
    shape.
    """

    dtypes: tuple[str, ...] | None = None
    shape: tuple[int | None, ...] | None = None
    description: str = ""

    def problem(self, arr: np.ndarray) -> str | None:
        """None when ``arr`` fits, else a one-line description of what is wrong."""
        if self.dtypes is not None and not any(arr.dtype == np.dtype(d) for d in self.dtypes):
            want = " or ".join(str(np.dtype(d)) for d in self.dtypes)
            return f"dtype {arr.dtype} where {want} is required"
        if self.shape is not None:
            want = "(" + ", ".join("n" if s is None else str(s) for s in self.shape) + ")"
            if arr.ndim != len(self.shape) or any(
                s is not None and s != a for s, a in zip(self.shape, arr.shape)
            ):
                return f"shape {tuple(arr.shape)} where {want} is required"
        return None


#: fnmatch pattern on the key -> schema; every matching schema must hold.
ARRAY_SCHEMAS: dict[str, ArraySchema] = {}
#: fnmatch pattern on the key -> check(value) returning None or a problem string.
VALUE_SCHEMAS: dict[str, Callable[[Any], str | None]] = {}


def register_array_schema(pattern: str, *, dtypes: Iterable[str] | None = None,
                          shape: Iterable[int | None] | None = None,
                          description: str = "") -> ArraySchema:
    """Require arrays whose key matches ``pattern`` (fnmatch) to have these dtypes / shape."""
    schema = ArraySchema(None if dtypes is None else tuple(dtypes),
                         None if shape is None else tuple(shape), description)
    ARRAY_SCHEMAS[pattern] = schema
    return schema


def register_value_schema(pattern: str, check: Callable[[Any], str | None]) -> None:
    """Require values whose key matches ``pattern`` to pass ``check`` (None = fine)."""
    VALUE_SCHEMAS[pattern] = check


def _array_schema_problem(key: str, arr: np.ndarray) -> str | None:
    for pattern, schema in ARRAY_SCHEMAS.items():
        if fnmatch.fnmatchcase(key, pattern):
            problem = schema.problem(arr)
            if problem:
                return problem
    return None


def _value_schema_problem(key: str, value: Any) -> str | None:
    for pattern, check in VALUE_SCHEMAS.items():
        if fnmatch.fnmatchcase(key, pattern):
            problem = check(value)
            if problem:
                return problem
    return None


# ----------------------------------------------------------------------------------- helpers
def _check_key(key: Any) -> str:
    if not isinstance(key, str) or not key:
        raise TypeError(f"project keys are non-empty strings, not {key!r}")
    if len(key) > _MAX_KEY_LEN:
        raise ValueError(f"project key longer than {_MAX_KEY_LEN} characters: {key[:40]!r}...")
    if any(ord(c) < 32 or ord(c) == 127 for c in key):
        raise ValueError(f"project key contains control characters: {key!r}")
    return key


def normalise_value(value: Any, where: str = "value") -> Any:
    """A deep copy of ``value`` in the JSON data model, or TypeError/ValueError.

    Tuples become lists and numpy scalars become Python numbers; dict keys must be strings;
    floats must be finite (JSON has no NaN). What comes back is exactly what a save/load returns.
    """
    if value is None or isinstance(value, bool):
        return value
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        v = int(value)
        if v.bit_length() > _MAX_INT_BITS:
            raise ValueError(f"{where}: an integer of more than {MAX_INT_DIGITS} digits is not "
                             f"storable")
        return v
    if isinstance(value, float | np.floating):
        f = float(value)
        if not math.isfinite(f):
            raise ValueError(f"{where}: {f} is not storable (JSON numbers must be finite)")
        return f
    if isinstance(value, str):
        try:
            value.encode("utf-8")
        except UnicodeEncodeError as err:
            raise ValueError(f"{where}: string is not valid Unicode ({err})") from None
        return str(value)
    if isinstance(value, list | tuple):
        return [normalise_value(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise TypeError(f"{where}: dict key {k!r} is not a string")
            out[str(k)] = normalise_value(v, f"{where}.{k}")
        return out
    if isinstance(value, np.ndarray):
        raise TypeError(f"{where}: numpy arrays go in set_array(), not set_value()")
    raise TypeError(f"{where}: {type(value).__name__} is not JSON data")


def _frozen_array(arr: Any, key: str) -> np.ndarray:
    a = np.array(arr, copy=True, order="C")
    if a.dtype.kind not in ARRAY_KINDS or a.dtype.names is not None:
        raise TypeError(f"array '{key}': dtype {a.dtype} cannot be stored "
                        f"(allowed kinds: bool, int, uint, float, complex, str, bytes)")
    a.flags.writeable = False
    return a


def array_digest(arr: np.ndarray) -> str:
    """sha1 hex of dtype, shape and C-order bytes: the content address of a stored array."""
    h = hashlib.sha1()
    h.update(f"{arr.dtype.str}|{','.join(map(str, arr.shape))}|".encode())
    h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


def _safe_stem(key: str) -> str:
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", key)[:40].strip("._-")
    return stem or "array"



def _same_json(a: Any, b: Any) -> bool:
    """Equality that also tells 1 from 1.0 and True from 1 (JSON keeps them apart)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same_json(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(_same_json(x, y) for x, y in zip(a, b))
    if isinstance(a, float):
        return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)
    return a == b


def _same_array(a: np.ndarray, b: np.ndarray) -> bool:
    """Same dtype (byte order included), shape and bytes (so NaN payloads and -0.0 count)."""
    return a.dtype.str == b.dtype.str and a.shape == b.shape and a.tobytes() == b.tobytes()
