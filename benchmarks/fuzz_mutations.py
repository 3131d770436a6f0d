"""Mutations for the reader fuzz harness (``benchmarks/fuzz_readers.py``): seeded edits of text,
JSON, ``.npz`` and WAV files and special files in their place. Every function takes a numpy
``Generator``, so an input is reproducible from its seed."""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import zipfile
from pathlib import Path

import numpy as np

#: The largest mutated text input (bytes): big enough for every limit, small enough to be quick.
MAX_INPUT_BYTES = 4 * 1024 * 1024
HOSTILE_NUMBERS = ["1e308", "-1e308", "1e999", "-1e999", "nan", "NaN", "inf", "-inf", "Infinity",
                   "-1", "0", "-0.0", "2.5e-8", "5e-324", "9e18", "1.8e19", "0.5", "4294967296",
                   "1180591620717411303424", "9" * 400, "1" + "0" * 5000, "1e-300", "3",
                   "1e5", "86401", "-86400", "0x10", "1_000", "١٢", ""]
HOSTILE_JSON = ['"3"', "null", "true", "[]", "{}", '""', '"x"', "-1", "0", "1e308", "-1e308",
                "0.5", "2.5e-8", "5e-324", "9e18", "1180591620717411303424", "1" + "0" * 5000,
                "NaN", "Infinity", "-Infinity", "[1e308]", '{"a": 1}', "[[[]]]",
                '"' + "A" * 100_000 + '"', "[" * 50_000 + "]" * 50_000,
                '{"a":' * 20_000 + "1" + "}" * 20_000, "[0.5, -1]", "[null]"]
HOSTILE_TEXT = ["\n", "\r", "\x00", "\t", "\ufeff", "\u2028", "\x1b[2J", "é", "\udcff", ";", ",",
                "#", "\"", "'", "///", "  ", "\\", "ʃ" * 40, "A" * 100_000]


# ------------------------------------------------------------------------------- mutations
_NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


def _spans_near(pattern: re.Pattern, text: str, rng: np.random.Generator, k: int = 1,
                group: int = 0) -> list[tuple[int, int]]:
    """``k`` matches of ``pattern``, each the first after a random position (cheap on big
    files: no list of every match); fewer when the text has fewer."""
    if len(text) < 20_000:
        spans = [m.span(group) for m in pattern.finditer(text)]
        if len(spans) <= k:
            return spans
        pick = sorted(rng.choice(len(spans), k, replace=False))
        return [spans[i] for i in pick]
    out = []
    for _ in range(k):
        m = pattern.search(text, int(rng.integers(0, len(text))))
        if m is None:
            m = pattern.search(text)
        if m is not None and m.span(group) not in out:
            out.append(m.span(group))
    return sorted(out)


_JSON_VALUE = re.compile(r':\s*("[^"]*"|-?[\d.eE+-]+|true|false|null|\[)')
_JSON_KEY = re.compile(r'"([A-Za-z_]+)"\s*:')
_DEEP = object()
HOSTILE_VALUES = [None, True, False, 0, -1, 1, 0.5, -0.5, 2.5e-8, 5e-324, 1e308, -1e308,
                  float("nan"), float("inf"), float("-inf"), 9 * 10 ** 18, 2 ** 70,
                  "", "3", "x", "A" * 100_000, "a\nb", [], {}, [None], [1e308], [[[]]],
                  {"a": 1}, _DEEP, "@BIGINT@", 86401.0, -86400.0, 1e5, 3.5]


def _json_paths(doc, path=()):
    yield path
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _json_paths(v, path + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _json_paths(v, path + (i,))


def mutate_json_tree(data: bytes, rng: np.random.Generator) -> bytes | None:
    """Replace, delete or duplicate one node of a JSON document (the text stays JSON, with
    NaN/Infinity allowed as Python writes them); None when ``data`` is not JSON."""
    try:
        doc = json.loads(data)
    except (ValueError, RecursionError):
        return None
    paths = list(_json_paths(doc))
    for _ in range(int(rng.integers(1, 3))):
        path = paths[int(rng.integers(0, len(paths)))]
        if not path:
            continue
        parent = doc
        try:
            for k in path[:-1]:
                parent = parent[k]
            key = path[-1]
            op = rng.random()
            if op < 0.12 and isinstance(parent, dict):
                del parent[key]
            elif op < 0.2 and isinstance(parent, list):
                parent.insert(key, parent[key])
            elif op < 0.28 and isinstance(parent[key], int | float) and not isinstance(
                    parent[key], bool):
                parent[key] = -parent[key] if rng.random() < 0.5 else parent[key] * 1e6
            else:
                v = HOSTILE_VALUES[int(rng.integers(0, len(HOSTILE_VALUES)))]
                parent[key] = v if v is not _DEEP else "@DEEP@"
        except (KeyError, IndexError, TypeError):
            continue
    try:
        text = json.dumps(doc)
    except (ValueError, RecursionError):
        return None
    return (text.replace('"@DEEP@"', "[" * 30_000 + "]" * 30_000)
            .replace('"@BIGINT@"', "1" + "0" * 5000).encode())


def mutate_text(data: bytes, rng: np.random.Generator, *, json_like: bool = False) -> bytes:
    """One to three random edits of a text file (see the module docstring); a JSON file gets
    an edit of its tree (keeping it JSON) two times in three."""
    if json_like and rng.random() < 0.67:
        out = mutate_json_tree(data, rng)
        if out is not None:
            return out
    for _ in range(int(rng.integers(1, 4))):
        data = _mutate_text_once(data, rng, json_like)
        data = data[:MAX_INPUT_BYTES]
    return data


def _mutate_text_once(data: bytes, rng: np.random.Generator, json_like: bool) -> bytes:
    kind = int(rng.integers(0, 12))
    n = len(data)
    if n == 0:
        return b"x"
    if kind == 0:  # bit flips
        b = bytearray(data)
        for _ in range(int(rng.integers(1, 6))):
            b[int(rng.integers(0, n))] ^= 1 << int(rng.integers(0, 8))
        return bytes(b)
    if kind == 1:  # truncate
        return data[: int(rng.integers(0, n))]
    text = data.decode("utf-8", errors="surrogateescape")
    lines = (text.splitlines(keepends=True) or [text]) if kind in (2, 7, 9) else []
    if kind == 2:  # repeat, delete or move lines
        i = int(rng.integers(0, len(lines)))
        op = int(rng.integers(0, 3))
        if op == 0:
            lines.insert(int(rng.integers(0, len(lines) + 1)), lines[i] * int(rng.integers(1, 4)))
        elif op == 1:
            del lines[i]
        else:
            lines.insert(int(rng.integers(0, len(lines))), lines.pop(i))
        text = "".join(lines)
    elif kind in (3, 4, 5):  # a number becomes a hostile one
        spans = _spans_near(_NUMBER, text, rng)
        if spans:
            a, b = spans[0]
            pool = HOSTILE_JSON if json_like and kind == 5 else HOSTILE_NUMBERS
            text = text[:a] + pool[int(rng.integers(0, len(pool)))] + text[b:]
    elif kind == 6:  # hostile characters inserted
        i = int(rng.integers(0, len(text) + 1))
        text = text[:i] + HOSTILE_TEXT[int(rng.integers(0, len(HOSTILE_TEXT)))] + text[i:]
    elif kind == 7:  # a very long line or label
        i = int(rng.integers(0, len(lines) + 1))
        width = int(rng.choice([1000, 140_000, 300_000]))
        filler = rng.choice(["A", "9", "p", "ʃ", ",", "\t", "0.1 "])
        lines.insert(i, str(filler) * (width // len(str(filler))) + "\n")
        text = "".join(lines)
    elif kind == 8 and json_like:  # a JSON value becomes a hostile one / wrong type
        spans = _spans_near(_JSON_VALUE, text, rng, group=1)
        if spans:
            a, b = spans[0]
            text = text[:a] + HOSTILE_JSON[int(rng.integers(0, len(HOSTILE_JSON)))] + text[b:]
    elif kind == 9:  # many lines: a long track of consonants, a long run of one label
        i = int(rng.integers(0, len(lines)))
        reps = min(int(rng.integers(200, 3000)), MAX_INPUT_BYTES // max(1, len(lines[i])))
        text = "".join(lines[:i]) + lines[i] * reps + "".join(lines[i:])
    elif kind == 10:  # swap two numbers (reversed intervals)
        spans = _spans_near(_NUMBER, text, rng, k=2)
        if len(spans) == 2 and spans[0][1] <= spans[1][0]:
            (a, b), (c, d) = spans
            text = text[:a] + text[c:d] + text[b:c] + text[a:b] + text[d:]
    else:  # a JSON key renamed or removed
        keys = _spans_near(_JSON_KEY, text, rng, group=1)
        if keys:
            a, b = keys[0]
            text = text[:a] + ("" if rng.random() < 0.5 else "zz" + text[a:b]) + text[b:]
    return text.encode("utf-8", errors="surrogateescape")


def _npy_bytes(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, arr, allow_pickle=True)
    return buf.getvalue()


def _forged_header(arr: np.ndarray, shape: tuple) -> bytes:
    """An .npy member whose header declares ``shape`` but holds ``arr``'s data."""
    raw = _npy_bytes(arr)
    hlen = int.from_bytes(raw[8:10], "little")
    header = raw[10:10 + hlen].decode("latin1")
    header = re.sub(r"'shape': \([^)]*\)", f"'shape': {shape!r}".replace(",)", ",)"), header)
    header = header.rstrip("\n").rstrip() + " "
    pad = (-(10 + len(header) + 1)) % 64
    header = header + " " * pad + "\n"
    return raw[:8] + len(header).to_bytes(2, "little") + header.encode("latin1") + raw[10 + hlen:]


def hostile_array(arr: np.ndarray, rng: np.random.Generator) -> bytes:
    """The .npy bytes of a hostile replacement for ``arr``."""
    kind = int(rng.integers(0, 14))
    if kind == 0:
        return _npy_bytes(np.array([{"evil": 1}, None], dtype=object))
    if kind == 1:
        return _npy_bytes(np.zeros(3, dtype=[("a", "<f8"), ("b", "<i4")]))
    if kind == 2:
        return _npy_bytes(np.array(arr.ravel()[0] if arr.size else 0))
    if kind == 3:
        return _forged_header(arr, (2 ** 40,))
    if kind == 4:
        return _forged_header(arr, tuple(s + 1 for s in arr.shape) or (5,))
    if kind == 5 and arr.dtype.kind in "fc":
        a = arr.copy()
        if a.size:
            a.ravel()[int(rng.integers(0, a.size))] = np.nan
        return _npy_bytes(a)
    if kind == 6 and arr.dtype.kind in "fiu":
        return _npy_bytes((arr.astype(np.float64) * 0 + 1e300).astype(np.float64))
    if kind == 7:
        return _npy_bytes(np.full(arr.shape, "x", dtype="<U3"))
    if kind == 8 and arr.dtype.kind in "iu":
        return _npy_bytes(arr.astype(np.float64) + 0.5)
    if kind == 9:
        return _npy_bytes(np.zeros((0,) + arr.shape[1:], dtype=arr.dtype))
    if kind == 10 and arr.ndim >= 1:
        return _npy_bytes(arr.reshape(-1))
    if kind == 11 and arr.dtype.kind in "iu" and arr.size:
        a = arr.copy()
        a.ravel()[int(rng.integers(0, a.size))] = rng.choice([-1, 2 ** 31 - 1, 10 ** 6])
        return _npy_bytes(a)
    if kind == 12 and arr.dtype.kind == "U":
        return _npy_bytes(np.array("{" * 100_000))
    raw = bytearray(_npy_bytes(arr))  # bit flips in the header
    for _ in range(int(rng.integers(1, 4))):
        i = int(rng.integers(0, min(len(raw), 128)))
        raw[i] ^= 1 << int(rng.integers(0, 8))
    return bytes(raw)


#: Decoded members of the .npz seeds: id(seed bytes) -> (seed, [(name, raw .npy, method)]).
_NPZ_MEMBERS: dict[int, tuple[bytes, list[tuple[str, bytes, int]]]] = {}
#: Members at least this large (bytes) are written uncompressed when an archive is rebuilt:
#: recompressing the 17 MB of the ICT model's expressions took 0.2 s per input.
_STORE_FROM = 1 << 20


def _npz_members(data: bytes) -> list[tuple[str, bytes, int]]:
    """The members of an .npz seed, decoded once per seed (seeds are long-lived bytes)."""
    hit = _NPZ_MEMBERS.get(id(data))
    if hit is not None and hit[0] is data:
        return hit[1]
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        members = [(i.filename, zf.read(i), i.compress_type) for i in zf.infolist()]
    _NPZ_MEMBERS[id(data)] = (data, members)
    return members


def mutate_npz(data: bytes, rng: np.random.Generator) -> bytes:
    """A hostile version of an .npz: raw byte edits, truncation, or one member replaced.

    A rebuilt archive keeps small members compressed as they were (level 1) and stores large
    ones, so that a mutation of a big model costs milliseconds, not a recompression."""
    kind = int(rng.integers(0, 5))
    if kind == 0:
        b = bytearray(data)
        for _ in range(int(rng.integers(1, 8))):
            b[int(rng.integers(0, len(b)))] ^= 1 << int(rng.integers(0, 8))
        return bytes(b)
    if kind == 1:
        return data[: int(rng.integers(0, len(data)))]
    members = {n: (raw, method) for n, raw, method in _npz_members(data)}
    names = sorted(members)
    name = names[int(rng.integers(0, len(names)))]
    if kind == 2:  # drop or rename a member
        if rng.random() < 0.5:
            del members[name]
        else:
            members["zz" + name] = members.pop(name)
    else:
        raw, method = members[name]
        arr = np.load(io.BytesIO(raw), allow_pickle=False)
        if kind == 3 and arr.dtype.kind == "U" and arr.size == 1:  # the JSON inside
            text = mutate_text(str(arr.reshape(())[()]).encode(), rng, json_like=True)
            members[name] = (_npy_bytes(np.array(text.decode("utf-8", errors="replace"))),
                             method)
        else:
            members[name] = (hostile_array(arr, rng), method)
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as zf:
        for n, (raw, method) in members.items():
            if len(raw) >= _STORE_FROM:
                method = zipfile.ZIP_STORED
            zf.writestr(n, raw, compress_type=method, compresslevel=1)
    return out.getvalue()


def mutate_wav(data: bytes, rng: np.random.Generator) -> bytes:
    """Header edits (rates of 2 Hz .. 2^31-1 Hz, channel counts, sizes), flips, truncation,
    float data with NaN."""
    b = bytearray(data)
    kind = int(rng.integers(0, 5))
    if kind == 0 and len(b) >= 44:
        rate = int(rng.choice([2, 7, 64, 1000, 3999, 8000, 44100, 768001, 2 ** 31 - 1]))
        b[24:28] = rate.to_bytes(4, "little")
        b[28:32] = (rate * 2).to_bytes(4, "little", signed=False) if rate < 2 ** 30 else b[28:32]
    elif kind == 1 and len(b) >= 44:
        b[22:24] = int(rng.choice([0, 3, 65, 1000, 65535])).to_bytes(2, "little")
    elif kind == 2:
        return bytes(b[: int(rng.integers(0, len(b)))])
    elif kind == 3 and len(b) >= 44:
        b[40:44] = int(rng.choice([0, 1, 2 ** 31, 2 ** 32 - 1])).to_bytes(4, "little")
    else:
        for _ in range(int(rng.integers(1, 8))):
            b[int(rng.integers(0, len(b)))] ^= 1 << int(rng.integers(0, 8))
    return bytes(b)


def special_file(path: Path, rng: np.random.Generator) -> str:
    """Replace ``path`` by a special file; returns what it is."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()
    kind = int(rng.integers(0, 5))
    if kind == 0:
        os.mkfifo(path)
        return "fifo"
    if kind == 1:
        os.symlink("/dev/zero", path)
        return "dev-zero"
    if kind == 2:
        path.mkdir()
        return "folder"
    if kind == 3:
        path.write_bytes(b"")
        return "empty"
    os.symlink(path.name, path)  # a symlink loop
    return "loop"


def _flip(data: bytes, rng: np.random.Generator, lo: int = 0, hi: int | None = None) -> bytes:
    b = bytearray(data)
    hi = len(b) if hi is None else min(hi, len(b))
    if hi <= lo:
        return bytes(b)
    for _ in range(int(rng.integers(1, 8))):
        b[int(rng.integers(lo, hi))] ^= 1 << int(rng.integers(0, 8))
    return bytes(b)


def mutate_binary(data: bytes, rng: np.random.Generator, *, header: int = 512) -> bytes:
    """A binary file with a header: flips in the header (counts, offsets), flips anywhere,
    truncation, a header word forged to 0 / 1 / 0xFFFF / 0x7FFF, or a block repeated."""
    kind = int(rng.integers(0, 5))
    if kind == 0:
        return _flip(data, rng, 0, header)
    if kind == 1:
        return _flip(data, rng)
    if kind == 2:
        return data[: int(rng.integers(0, len(data)))]
    if kind == 3 and len(data) >= 24:
        b = bytearray(data)
        i = 2 * int(rng.integers(0, min(header, len(b)) // 2))
        b[i:i + 2] = int(rng.choice([0, 1, 0xFFFF, 0x7FFF, 0x8000])).to_bytes(2, "little")
        return bytes(b)
    a = int(rng.integers(0, len(data)))
    n = int(rng.integers(1, 4096))
    return data[:a] + data[a:a + n] * int(rng.integers(2, 50)) + data[a:]


def mutate_ply(data: bytes, rng: np.random.Generator) -> bytes:
    """A PLY: its text header edited like a text file (counts, types, formats), or its binary
    body flipped or cut; an ASCII PLY is edited as text throughout."""
    end = data.find(b"end_header")
    if end < 0 or b"format ascii" in data[:end]:
        return mutate_text(data, rng)
    cut = data.find(b"\n", end) + 1
    r = rng.random()
    if r < 0.45:
        return mutate_text(data[:cut], rng) + data[cut:]
    if r < 0.6:
        return data[: int(rng.integers(0, len(data)))]
    return data[:cut] + _flip(data[cut:], rng)


def mutate_glb(data: bytes, rng: np.random.Generator) -> bytes:
    """A GLB: its JSON chunk edited as JSON (accessor counts, offsets, buffer URIs ...) and the
    container rebuilt, chunk lengths forged, flips in the binary chunk, truncation."""
    import struct

    if len(data) < 20 or data[:4] != b"glTF":
        return mutate_binary(data, rng, header=64)
    jlen = struct.unpack_from("<I", data, 12)[0]
    js = data[20:20 + jlen]
    rest = data[20 + jlen:]
    r = rng.random()
    if r < 0.55:
        doc = js.rstrip(b" ")
        if rng.random() < 0.25:  # an external or hostile buffer / image URI
            uri = str(rng.choice(["/dev/zero", "../../etc/passwd", "missing.bin",
                                  "data:application/octet-stream;base64,@@@", "data:", "x\x00y",
                                  "fifo.bin", "input.glb"]))
            doc = doc.replace(b'"byteLength"', b'"uri": ' + json.dumps(uri).encode()
                              + b', "byteLength"', 1)
        else:
            doc = mutate_text(doc, rng, json_like=True)
        doc += b" " * (-len(doc) % 4)
        body = struct.pack("<I", len(doc)) + b"JSON" + doc + rest
        return b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body
    if r < 0.7:
        b = bytearray(data)
        at = int(rng.choice([8, 12, 20 + jlen]))
        if at + 4 <= len(b):
            b[at:at + 4] = struct.pack("<I", int(rng.choice([0, 3, 2 ** 31, 2 ** 32 - 1,
                                                             len(data) * 2])))
        return bytes(b)
    if r < 0.85:
        return data[: int(rng.integers(0, len(data)))]
    return data[:20 + jlen] + _flip(rest, rng)
