"""The manifest of a batch: one line per item, as CSV (a header row names the columns) or as
JSON lines (one object per line). Blank lines and lines starting with ``#`` are skipped.

:func:`read_manifest` gives one :class:`Row` per item line with its line number; a line that
cannot be read (broken JSON, more cells than columns) is a row with a ``problem``, so that it is
reported as a failed item and does not stop the batch. What the columns mean is the command's
business (:mod:`app.cli.batch`).
"""

from __future__ import annotations

import csv
import io
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

from app.errors import InputFileError

#: the characters an item id may have: it names the item's output files
ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")
MAX_BYTES = 256 << 20


@dataclass
class Row:
    line: int
    fields: dict = field(default_factory=dict)
    problem: str | None = None

    def get(self, name: str, default=None):
        v = self.fields.get(name)
        return default if v is None or (isinstance(v, str) and not v.strip()) else v

    @property
    def id(self) -> str:
        v = self.fields.get("id")
        return str(v).strip() if v is not None and str(v).strip() else f"line{self.line}"


def read_manifest(path: str | Path) -> list[Row]:
    """The rows of a ``.csv`` or ``.jsonl`` / ``.ndjson`` / ``.json`` manifest (JSON lines)."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if not path.is_file():
            raise InputFileError(path, "is not a file; give a manifest (.csv or .jsonl)")
        if size > MAX_BYTES:
            raise InputFileError(path, f"is {size >> 20} MiB; a manifest is at most "
                                       f"{MAX_BYTES >> 20} MiB")
        raw = path.read_bytes()
    except FileNotFoundError:
        raise InputFileError(path, "no such manifest") from None
    except OSError as err:
        raise InputFileError(path, f"cannot read the manifest ({err.strerror or err})") from None
    if b"\0" in raw:
        raise InputFileError(path, "is a binary file, not a manifest (.csv or .jsonl)")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise InputFileError(path, f"not UTF-8 text (byte {err.start})") from None
    suffix = path.suffix.lower()
    if suffix in (".jsonl", ".ndjson", ".json"):
        return _json_lines(text)
    if suffix in (".csv", ".tsv"):
        return _table(path, text, "\t" if suffix == ".tsv" else ",")
    raise InputFileError(path, "a manifest ends in .csv, .tsv or .jsonl")


def _json_lines(text: str) -> list[Row]:
    rows = []
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        try:
            obj = json.loads(line)
        except ValueError as err:
            rows.append(Row(n, problem=f"line {n}: not JSON ({err.msg})"))
            continue
        if not isinstance(obj, dict):
            rows.append(Row(n, problem=f"line {n}: expected a JSON object"))
            continue
        rows.append(Row(n, {str(k): v for k, v in obj.items()}))
    return rows


def _table(path: Path, text: str, delimiter: str) -> list[Row]:
    lines = [(n, line) for n, line in enumerate(text.splitlines(), 1)
             if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise InputFileError(path, "has no header row (id, character, text or phonemes, ...)")
    header = [h.strip().lower() for h in next(csv.reader([lines[0][1]], delimiter=delimiter))]
    if "id" not in header:
        raise InputFileError(path, f"the header row {','.join(header)[:120]!r} has no 'id' "
                                   "column", field="header")
    rows = []
    for n, line in lines[1:]:
        try:
            cells = next(csv.reader(io.StringIO(line), delimiter=delimiter))
        except csv.Error as err:
            rows.append(Row(n, problem=f"line {n}: {err}"))
            continue
        if len(cells) > len(header):
            rows.append(Row(n, {"id": cells[0]} if cells else {},
                            problem=f"line {n}: {len(cells)} cells for {len(header)} columns"))
            continue
        rows.append(Row(n, {h: c.strip() for h, c in zip(header, cells)}))
    return rows
