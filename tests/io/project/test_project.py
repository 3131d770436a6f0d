"""Project document: exact round trips, the store's semantics, validation, migrations, autosave."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from app.errors import Cancelled, InputFileError, UserError
from app.io.atomic import is_temp_name
from app.io.project import document as projmod
from app.io.project import schema as project_schema
from app.io.project.document import (
    MIGRATIONS,
    SCHEMA_VERSION,
    Project,
    find_recovery,
    list_autosaves,
    register_array_schema,
)


def _tree_digest(folder: Path) -> dict[str, str]:
    """relative path -> sha1 of every file under folder (to prove nothing was touched)."""
    return {str(p.relative_to(folder)): hashlib.sha1(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


VALUES = {
    "characters/anna/weights": [0.1, 0.2, 0.7],
    "edits": {"visemes": [{"t": 1.25, "name": "p_b_m", "dt": -0.04}], "ok": True, "n": None},
    "unicode key é漢": "strings ✓ \u2028 \"quoted\" \\ back",
    "big": 2**80 + 1,
    "tiny": 5e-324,
    "negzero": -0.0,
    "mixed": [1, 1.0, True, "1", [], {}],
}


def _arrays() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(7)
    nan_payload = np.frombuffer(np.uint64(0x7FF8_0000_DEAD_BEEF).tobytes(), dtype="<f8")
    return {
        "recordings/r1/dots": rng.normal(size=(25, 116, 3)),
        "f32": rng.normal(size=(7, 3)).astype(np.float32),
        "i8": rng.integers(-128, 127, size=40, dtype=np.int8),
        "u64": np.array([0, 2**64 - 1], dtype=np.uint64),
        "bools": rng.random((4, 5)) > 0.5,
        "c128": rng.normal(size=3) + 1j * rng.normal(size=3),
        "labels": np.array(["sil", "p_b_m", "ɑː"]),
        "bytes": np.array([b"ab", b"\x00c"]),
        "bigendian": np.arange(5, dtype=">i4"),
        "scalar": np.array(3.5),
        "empty": np.zeros((0, 3)),
        "nan": np.concatenate([nan_payload, [np.nan, -0.0, np.inf]]),
        "fortran": np.asfortranarray(rng.normal(size=(3, 4))),
        "shared/content": np.arange(6.0),
        "shared/content2": np.arange(6.0),  # same bytes under two keys
    }


def _filled(name="demo") -> Project:
    p = Project.new(name)
    for k, v in VALUES.items():
        p.set_value(k, v)
    for k, a in _arrays().items():
        p.set_array(k, a)
    return p


def _assert_exact(a: Project, b: Project) -> None:
    assert a.name == b.name
    assert a.value_keys() == b.value_keys() and a.array_keys() == b.array_keys()
    for k in a.value_keys():
        assert json.dumps(a.get_value(k)) == json.dumps(b.get_value(k)), k
    for k in a.array_keys():
        x, y = a.get_array(k), b.get_array(k)
        assert x.dtype.str == y.dtype.str and x.shape == y.shape, k
        assert x.tobytes() == y.tobytes(), k
    assert a.same_content(b)


# ------------------------------------------------------------------------------ round trip
def test_round_trip_is_exact(tmp_path):
    p = _filled()
    out = p.save(tmp_path / "demo")
    assert out == tmp_path / "demo.vsproj" and p.path == out and not p.dirty
    q = Project.load(out)
    _assert_exact(p, q)
    assert not q.dirty and q.path == out
    # types that JSON could blur stay apart
    mixed = q.get_value("mixed")
    assert [type(v) for v in mixed] == [int, float, bool, str, list, dict]
    assert str(q.get_value("negzero")) == "-0.0" and q.get_value("big") == 2**80 + 1
    # arrays come back read-only with their dtype (byte order included)
    assert q.get_array("bigendian").dtype.str == ">i4"
    assert not q.get_array("f32").flags.writeable
    # a second save of the loaded copy reproduces the array files exactly
    q.save(tmp_path / "copy")
    a = {k: v for k, v in _tree_digest(out).items() if k != "project.json"}
    b = {k: v for k, v in _tree_digest(tmp_path / "copy.vsproj").items() if k != "project.json"}
    assert a == b
    copy = Project.load(tmp_path / "copy.vsproj" / "project.json")
    assert copy.name == "copy"  # named after its new folder, as `project new` names one
    copy.set_name(p.name)
    _assert_exact(p, copy)


def test_save_as_names_the_project_after_its_folder(tmp_path):
    """One naming rule for `project new` and Save As: an "untitled" project, or one named after
    its old folder, takes the new folder's name; a name the user chose stays."""
    p = Project.new("untitled")
    names = []
    p.name_changed.connect(names.append)
    p.save(tmp_path / "interview")
    assert p.name == "interview" and names == ["interview"]
    assert Project.load(tmp_path / "interview.vsproj").name == "interview"
    p.save(tmp_path / "take2")  # still named after its folder: follows it
    assert p.name == "take2"
    p.set_name("Anna, session 3")
    p.save(tmp_path / "take3")
    assert p.name == "Anna, session 3"
    q = Project.new("untitled")
    bad = tmp_path / "file.txt"
    bad.write_text("x")
    with pytest.raises(UserError):
        q.save(bad / "inside")  # cannot be written: the name stays
    assert q.name == "untitled"


def test_arrays_load_with_allow_pickle_false(tmp_path, monkeypatch):
    p = _filled()
    out = p.save(tmp_path / "demo")
    calls = []
    real = np.load

    def spy(*args, **kwargs):
        calls.append(kwargs.get("allow_pickle"))
        return real(*args, **kwargs)

    monkeypatch.setattr(projmod.np, "load", spy)
    Project.load(out)
    assert all(c is False for c in calls)  # the guarded reader never calls np.load at all


def test_store_semantics_copies_and_events():
    p = Project.new("x")
    seen, dirt = [], []
    p.changed.connect(seen.append)
    p.dirty_changed.connect(dirt.append)
    data = {"a": [1, 2]}
    p.set_value("k", data)
    data["a"].append(3)  # the caller's object is not the stored one
    assert p.get_value("k") == {"a": [1, 2]}
    got = p.get_value("k")
    got["a"].clear()
    assert p.get_value("k") == {"a": [1, 2]}
    p.set_value("k", {"a": [1, 2]})  # no change: no event, no revision
    assert seen == ["k"] and dirt == [True] and p.revision == 1
    arr = np.arange(4.0)
    p.set_array("k", arr)  # a key holds a value or an array, never both
    arr[0] = 99
    assert p.kind("k") == "array" and p.get_value("k", "dflt") == "dflt"
    assert p.get_array("k")[0] == 0
    with pytest.raises(ValueError):
        p.get_array("k")[0] = 1
    assert p.set_value("t", (1, 2)) is None and p.get_value("t") == [1, 2]
    assert p.delete("k") and not p.delete("k") and "k" not in p
    assert p.get_array("k", None) is None
    with pytest.raises(KeyError):
        p.get_array("k")
    assert seen == ["k", "k", "t", "k"]
    p.set_dirty(False)
    assert dirt == [True, False] and not p.dirty


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), {1: "x"}, {"a": object()}, b"raw",
                                 np.zeros(3)])
def test_set_value_rejects_what_json_cannot_hold_exactly(bad):
    p = Project.new("x")
    with pytest.raises((TypeError, ValueError)):
        p.set_value("k", bad)
    assert "k" not in p and not p.dirty


@pytest.mark.parametrize("bad", [np.array([{}, None], dtype=object),
                                 np.zeros(2, dtype=[("a", "f4"), ("b", "i4")]),
                                 np.array(["2020-01-01"], dtype="datetime64[D]")])
def test_set_array_rejects_unstorable_dtypes(bad):
    p = Project.new("x")
    with pytest.raises(TypeError):
        p.set_array("k", bad)


@pytest.mark.parametrize("key", ["", "a\nb", "x" * 201, 3])
def test_bad_keys(key):
    with pytest.raises((TypeError, ValueError)):
        Project.new("x").set_value(key, 1)


def test_unchanged_arrays_are_not_rewritten_and_unused_files_go(tmp_path):
    p = Project.new("x")
    p.set_array("keep", np.arange(1000.0))
    p.set_array("change", np.zeros(10))
    out = p.save(tmp_path / "x")
    arrays = out / "arrays"
    keep_file = next(arrays.glob("keep-*.npz"))
    keep_inode = keep_file.stat().st_ino
    old_change = next(arrays.glob("change-*.npz"))
    (arrays / ".leftover.npz.tmp-abc123").write_bytes(b"half a file")  # from a killed save
    p.set_array("change", np.ones(10))
    p.save()
    assert keep_file.stat().st_ino == keep_inode  # content-addressed: untouched
    assert not old_change.exists()
    names = sorted(f.name for f in arrays.iterdir())
    assert len(names) == 2 and not any(is_temp_name(n) for n in names)
    p.delete("change")
    p.save()
    assert [f.name for f in arrays.iterdir()] == [keep_file.name]
    assert Project.load(out).array_keys() == ["keep"]


def test_save_as_and_refusals(tmp_path):
    p = _filled()
    first = p.save(tmp_path / "a.vsproj")
    before = _tree_digest(first)
    p.set_value("extra", 1)
    second = p.save(tmp_path / "b")
    assert p.path == second and _tree_digest(first) == before
    assert "extra" not in Project.load(first) and "extra" in Project.load(second)
    with pytest.raises(UserError, match="never been saved"):
        Project.new("y").save()
    other = tmp_path / "docs.vsproj"
    other.mkdir()
    (other / "letter.txt").write_text("mine")
    with pytest.raises(UserError, match="not a Viseme Studio project"):
        p.save(other)
    assert [f.name for f in other.iterdir()] == ["letter.txt"]
    (tmp_path / "file.vsproj").write_text("x")
    with pytest.raises(UserError, match="is a file"):
        p.save(tmp_path / "file.vsproj")
    damaged = tmp_path / "damaged.vsproj"  # our own folder whose project.json got lost
    (damaged / "arrays").mkdir(parents=True)
    p.save(damaged)
    _assert_exact(p, Project.load(damaged))
    empty = tmp_path / "empty.vsproj"
    empty.mkdir()
    p.save(empty)
    _assert_exact(p, Project.load(empty))


def test_cancel_during_save_leaves_old_project(tmp_path):
    p = _filled()
    out = p.save(tmp_path / "demo")
    before = _tree_digest(out)
    p.set_array("recordings/r1/dots", np.zeros((2, 2)))
    p.set_array("new", np.ones(3))

    def cancel_midway(fraction, message):
        if fraction > 0.5:
            raise Cancelled()

    with pytest.raises(Cancelled):
        p.save(progress=cancel_midway)
    assert p.dirty
    # new array files may exist (unreferenced) but no temp file and the old json rules
    assert not [f for f in out.rglob("*") if is_temp_name(f.name)]
    q = Project.load(out)
    assert "new" not in q and q.get_array("recordings/r1/dots").shape == (25, 116, 3)
    assert _tree_digest(out)["project.json"] == before["project.json"]
    with pytest.raises(Cancelled):  # a cancelled first save into a new folder leaves nothing
        p.save(tmp_path / "fresh", progress=cancel_midway)
    assert sorted(f.name for f in tmp_path.iterdir()) == ["demo.vsproj"]


def test_schema_checked_on_set_and_on_load(tmp_path, monkeypatch):
    monkeypatch.setattr(project_schema, "ARRAY_SCHEMAS", {})
    p = Project.new("x")
    p.set_array("characters/a/shape", np.zeros((4, 3)))
    p.set_array("characters/b/shape", np.zeros((5, 2)))
    out = p.save(tmp_path / "x")
    register_array_schema("characters/*/shape", dtypes=["float64", "float32"], shape=[None, 3])
    with pytest.raises(ValueError, match=r"shape \(2, 2\)"):
        p.set_array("characters/c/shape", np.zeros((2, 2)))
    with pytest.raises(ValueError, match="dtype int64"):
        p.set_array("characters/c/shape", np.zeros((2, 3), dtype=np.int64))
    p.set_array("characters/c/shape", np.zeros((2, 3), dtype=np.float32))
    with pytest.raises(InputFileError) as err:
        Project.load(out)
    assert err.value.field == "arrays.characters/b/shape" and "(n, 3) is required" in str(err.value)


def test_value_schema(tmp_path, monkeypatch):
    monkeypatch.setattr(project_schema, "VALUE_SCHEMAS", {})
    p = Project.new("x")
    p.set_value("fps", -5)
    out = p.save(tmp_path / "x")
    projmod.register_value_schema(
        "fps", lambda v: None if isinstance(v, int | float) and v > 0 else "must be > 0")
    with pytest.raises(ValueError, match="must be > 0"):
        p.set_value("fps", 0)
    with pytest.raises(InputFileError) as err:
        Project.load(out)
    assert err.value.field == "values.fps"


# ------------------------------------------------------------------------------ bad input
def _saved(tmp_path) -> Path:
    p = Project.new("v")
    p.set_value("a", 1)
    p.set_array("dots", np.arange(12.0).reshape(4, 3))
    p.set_array("ids", np.arange(5))
    return p.save(tmp_path / "v")


def _edit_json(folder: Path, fn) -> None:
    doc = json.loads((folder / "project.json").read_text())
    fn(doc)
    (folder / "project.json").write_text(json.dumps(doc))


def _npz(folder: Path, key: str) -> Path:
    doc = json.loads((folder / "project.json").read_text())
    return folder / doc["arrays"][key]["file"]


PNG = (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x00\x00\x01\x00\x00\x00\x01\x08\x02\x00\x00"
       b"\x00\x90wS\xde" + b"\x00\x00\x00\x0cIDATx\x9cc\xf8\xcf\xc0\x00\x00\x03\x01\x01\x00")


def _break_missing_folder(f):
    return f.parent / "nope.vsproj", "no such project folder", None, "nope.vsproj"


def _break_a_file(f):
    path = f.parent / "picture.vsproj"
    path.write_bytes(PNG)
    return path, "this is a file", None, "picture.vsproj"


def _break_no_manifest(f):
    (f / "project.json").unlink()
    return f, "missing", None, "project.json"


def _break_empty(f):
    (f / "project.json").write_bytes(b"")
    return f, "empty file", None, "project.json"


def _break_truncated_json(f):
    raw = (f / "project.json").read_bytes()
    (f / "project.json").write_bytes(raw[: len(raw) // 2])
    return f, "not valid JSON", None, "project.json"


def _break_png(f):
    (f / "project.json").write_bytes(PNG)
    return f, "not a text file", None, "project.json"


def _break_json_list(f):
    (f / "project.json").write_text("[1, 2]")
    return f, "expected a JSON object", None, "project.json"


def _break_foreign_json(f):
    (f / "project.json").write_text('{"type": "FeatureCollection", "features": []}')
    return f, "not a Viseme Studio project", "format", "project.json"


def _break_version_str(f):
    _edit_json(f, lambda d: d.update(schema_version="1"))
    return f, "whole number", "schema_version", "project.json"


def _break_version_float(f):
    _edit_json(f, lambda d: d.update(schema_version=1.0))
    return f, "whole number", "schema_version", "project.json"


def _break_version_bool(f):
    _edit_json(f, lambda d: d.update(schema_version=True))
    return f, "whole number", "schema_version", "project.json"


def _break_version_missing(f):
    _edit_json(f, lambda d: d.pop("schema_version"))
    return f, "missing", "schema_version", "project.json"


def _break_values_type(f):
    _edit_json(f, lambda d: d.update(values=[1]))
    return f, "must be an object", "values", "project.json"


def _break_nan_value(f):
    text = (f / "project.json").read_text().replace('"a": 1', '"a": NaN')
    (f / "project.json").write_text(text)
    return f, "NaN is not valid JSON", None, "project.json"


def _break_missing_array(f):
    p = _npz(f, "dots")
    p.unlink()
    return f, "missing array file", "arrays.dots", p.name


def _break_truncated_npz(f):
    p = _npz(f, "dots")
    p.write_bytes(p.read_bytes()[:100])
    return f, "truncated or damaged", "arrays.dots", p.name


def _break_empty_npz(f):
    p = _npz(f, "ids")
    p.write_bytes(b"")
    return f, "not an .npz array file (the file is empty)", "arrays.ids", p.name


def _break_png_as_npz(f):
    p = _npz(f, "ids")
    p.write_bytes(PNG)
    return f, "not an .npz array file (the file is a PNG image)", "arrays.ids", p.name


def _break_npz_member(f):
    p = _npz(f, "dots")
    with open(p, "wb") as fh:
        np.savez(fh, other=np.arange(12.0).reshape(4, 3))
    return f, "expected one array named 'array'", "arrays.dots", p.name


def _break_checksum(f):
    p = _npz(f, "dots")
    with open(p, "wb") as fh:
        np.savez(fh, array=np.arange(12.0).reshape(4, 3)[::-1].copy())
    return f, "checksum", "arrays.dots", p.name


def _break_flipped_byte(f):
    p = _npz(f, "dots")
    raw = bytearray(p.read_bytes())
    raw[-150] ^= 0xFF  # inside the stored data: the zip CRC (or our checksum) catches it
    p.write_bytes(bytes(raw))
    return f, "damaged", "arrays.dots", p.name


def _break_dtype_listed(f):
    _edit_json(f, lambda d: d["arrays"]["dots"].update(dtype="<f4"))
    return f, "project.json lists <f4", "arrays.dots", "dots-"


def _break_shape_listed(f):
    _edit_json(f, lambda d: d["arrays"]["dots"].update(shape=[3, 4]))
    return f, "lists <f8 (3, 4)", "arrays.dots", "dots-"


def _break_bad_shape_field(f):
    _edit_json(f, lambda d: d["arrays"]["dots"].update(shape=[4, -3]))
    return f, "list of sizes", "arrays.dots.shape", "project.json"


def _break_path_escape(f):
    _edit_json(f, lambda d: d["arrays"]["dots"].update(file="../../etc/passwd"))
    return f, "not an array file name", "arrays.dots.file", "project.json"


def _break_object_dtype(f):
    _edit_json(f, lambda d: d["arrays"]["dots"].update(dtype="|O"))
    return f, "not a storable dtype", "arrays.dots.dtype", "project.json"


def _break_key_clash(f):
    _edit_json(f, lambda d: d["values"].update(dots=3))
    return f, "both a value and an array", "arrays.dots", "project.json"


def _break_newer(f):
    _edit_json(f, lambda d: d.update(schema_version=SCHEMA_VERSION + 7))
    return f, "newer Viseme Studio", "schema_version", "project.json"


BREAKERS = [v for k, v in sorted(globals().items()) if k.startswith("_break_")]


@pytest.mark.parametrize("breaker", BREAKERS, ids=[b.__name__[7:] for b in BREAKERS])
def test_bad_project_names_file_and_problem(tmp_path, breaker):
    folder = _saved(tmp_path)
    path, problem, field, file_part = breaker(folder)
    open_project = _filled("open")
    before_open = open_project.snapshot()
    before_disk = _tree_digest(tmp_path)
    with pytest.raises(InputFileError) as info:
        Project.load(path)
    err = info.value
    msg = str(err)
    assert problem in msg, msg
    assert file_part in str(err.path) and str(err.path) in msg
    if field is not None:
        assert err.field == field and f"field '{field}'" in msg
    assert "\n" not in msg
    # loading never writes, and the project that was open is untouched
    assert _tree_digest(tmp_path) == before_disk
    assert open_project.same_content(_filled("open"))
    assert open_project.snapshot()[0] == before_open[0]


def test_cli_bad_project_one_line_exit_2(tmp_path, capsys):
    from app.cli import main

    folder = _saved(tmp_path)
    (folder / "project.json").write_bytes(PNG)
    assert main(["project", "info", str(folder)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("viseme-studio: error: ") and "project.json" in err[-1]
    assert "not a text file" in err[-1]


# ------------------------------------------------------------------------------ migrations
def _write_v0(folder: Path) -> None:
    """A synthetic schema-0 project: values lived under "data", arrays as raw npz names."""
    folder.mkdir()
    (folder / "arrays").mkdir()
    arr = np.arange(6, dtype=np.int32)
    digest = projmod.array_digest(arr)
    name = f"ids-{digest[:12]}.npz"
    with open(folder / "arrays" / name, "wb") as fh:
        np.savez(fh, array=arr)
    doc = {"format": "viseme-studio-project", "schema_version": 0, "name": "old",
           "data": {"fps": 25},
           "arrays": {"ids": {"file": f"arrays/{name}", "dtype": "<i4", "shape": [6],
                              "sha1": digest}}}
    (folder / "project.json").write_text(json.dumps(doc))


def test_migration_hook_runs_in_order(tmp_path, monkeypatch):
    folder = tmp_path / "old.vsproj"
    _write_v0(folder)
    with pytest.raises(InputFileError, match="no migration from version 0 to 1"):
        Project.load(folder)
    calls = []

    def v0_to_v1(doc):
        calls.append(doc["schema_version"])
        doc["values"] = doc.pop("data")
        return doc

    monkeypatch.setitem(MIGRATIONS, 0, v0_to_v1)
    p = Project.load(folder)
    assert calls == [0]
    assert p.get_value("fps") == 25 and p.get_array("ids").tolist() == list(range(6))
    assert p.migrated_from == 0 and p.dirty  # the file on disk is still the old version
    p.save()
    doc = json.loads((folder / "project.json").read_text())
    assert doc["schema_version"] == SCHEMA_VERSION and "data" not in doc
    assert calls == [0]
    assert not Project.load(folder).dirty and calls == [0]  # no migration on a current file


def test_failing_migration_is_an_input_error(tmp_path, monkeypatch):
    folder = tmp_path / "old.vsproj"
    _write_v0(folder)
    monkeypatch.setitem(MIGRATIONS, 0, lambda doc: doc["no-such-field"])
    with pytest.raises(InputFileError, match="cannot upgrade from schema 0: KeyError"):
        Project.load(folder)


def test_chain_of_migrations(tmp_path, monkeypatch):
    folder = tmp_path / "old.vsproj"
    _write_v0(folder)
    monkeypatch.setattr(project_schema, "SCHEMA_VERSION", 3)
    order = []
    for v in range(3):
        monkeypatch.setitem(MIGRATIONS, v, lambda d, v=v: (order.append(v), d)[1])
    monkeypatch.setitem(MIGRATIONS, 0, lambda d: (order.append(0), d.update(values=d.pop("data")),
                                                  d)[2])
    p = Project.load(folder)
    assert order == [0, 1, 2] and p.get_value("fps") == 25


# ------------------------------------------------------------------------------ autosave
def test_autosave_of_a_saved_project_and_recovery(tmp_path):
    p = _filled()
    out = p.save(tmp_path / "demo")
    before = _tree_digest(out)
    assert p.autosave() is None  # clean: nothing to do
    assert find_recovery(out) is None
    p.set_value("edits", {"new": 1})
    p.set_array("f32", np.zeros(2, np.float32))
    auto = p.autosave()
    assert auto == tmp_path / "demo.vsproj.autosave"
    assert p.dirty and p.path == out and _tree_digest(out) == before
    assert find_recovery(out) == auto and find_recovery(out / "project.json") == auto
    r = Project.recover(out)
    assert r.dirty and r.path == out and r.same_content(p)
    opened = Project.load(auto)  # opening the autosave folder itself is a recovery too
    assert opened.path == out and opened.dirty and opened.same_content(p)
    assert not Project.load(out).same_content(p)
    r.set_value("more", 2)
    assert r.autosave() == auto  # keeps autosaving to the same place
    r.save()
    assert not auto.exists() and find_recovery(out) is None and not r.dirty
    loaded = Project.load(out)
    assert loaded.same_content(r) and loaded.get_value("more") == 2


def test_stale_autosave_older_than_project_is_ignored(tmp_path):
    p = _filled()
    out = p.save(tmp_path / "demo")
    p.set_value("x", 1)
    auto = p.autosave()
    other = Project.load(out)  # e.g. a second window saves the project later
    other.set_value("y", 2)
    from app.io.project.document import (
        _write_folder,  # keep the autosave: write like a save elsewhere
    )
    header, arrays, _ = other._frozen_state(other._saved_at + 10, autosave=False)
    _write_folder(out, header, arrays)
    assert auto.exists() and find_recovery(out) is None
    with pytest.raises(UserError, match="no autosave newer"):
        Project.recover(out)


def test_recovery_when_project_is_damaged(tmp_path):
    p = _filled()
    out = p.save(tmp_path / "demo")
    p.set_value("x", 1)
    p.autosave()
    (out / "project.json").write_bytes(b"")
    assert find_recovery(out) == tmp_path / "demo.vsproj.autosave"
    assert Project.recover(out).get_value("x") == 1


def test_unsaved_project_autosaves_per_user(tmp_path, _autosave_dir):
    p = _filled("never saved")
    auto = p.autosave()
    assert auto.parent == _autosave_dir and auto.name.endswith(".vsproj")
    assert list_autosaves() == [auto]
    r = Project.recover(auto)
    assert r.path is None and r.dirty and r.same_content(p)
    import shutil
    moved = shutil.copytree(auto, tmp_path / "mailed-to-me.vsproj")  # recognised by its json
    assert Project.recover(moved).path is None and Project.recover(moved).same_content(p)
    with pytest.raises(UserError):
        r.save()
    saved = r.save(tmp_path / "rescued")
    assert not auto.exists() and list_autosaves() == []
    assert Project.load(saved).same_content(p)
    p.discard_autosave()  # nothing there: fine
    q = Project.new("tmp")
    q.set_value("a", 1)
    first = q.autosave()
    q.set_name("renamed")
    assert q.autosave() == first and list_autosaves() == [first]  # one folder per session
    q.discard_autosave()
    assert list_autosaves() == []


def test_autosave_does_not_touch_the_per_user_dir_for_saved_projects(tmp_path, _autosave_dir):
    p = _filled()
    p.autosave()
    assert len(list_autosaves()) == 1
    p.save(tmp_path / "demo")  # a clean save removes the per-user autosave too
    assert list_autosaves() == []
    p.set_value("k", 1)
    p.autosave()
    assert list_autosaves() == [] and (tmp_path / "demo.vsproj.autosave").is_dir()


def test_cli_new_info_recover(tmp_path, capsys):
    from app.cli import main

    path = tmp_path / "cli"
    assert main(["project", "new", str(path)]) == 0
    assert main(["project", "new", str(path)]) == 2  # exists
    p = Project.load(tmp_path / "cli.vsproj")
    assert p.name == "cli"
    p.set_array("dots", np.ones((3, 3)))
    p.autosave()
    capsys.readouterr()
    assert main(["project", "info", str(p.path)]) == 0
    out = capsys.readouterr().out
    assert "arrays: 0" in out and "cli.vsproj.autosave" in out and "valid: yes" in out
    assert main(["project", "recover", str(p.path)]) == 0
    assert Project.load(p.path).same_content(p)
    assert main(["project", "info", str(p.path)]) == 0
    out = capsys.readouterr().out
    assert "dots: float64 (3, 3)" in out and "recovery: none" in out
    assert main(["project", "recover", str(p.path)]) == 2


def test_save_time_stamps_are_ordered(tmp_path):
    """An autosave written right after a save must count as newer (no clock ties)."""
    p = Project.new("t")
    out = p.save(tmp_path / "t")
    for i in range(20):
        p.set_value("i", i)
        p.autosave()
        assert find_recovery(out) is not None
        p.save()
        assert find_recovery(out) is None


def test_on_disk_layout(tmp_path):
    """The on-disk layout is the one docs/project-format.md describes."""
    out = _saved(tmp_path)
    doc = json.loads((out / "project.json").read_text(encoding="utf-8"))
    assert doc["format"] == "viseme-studio-project" and doc["schema_version"] == 1
    entry = doc["arrays"]["dots"]
    assert entry["dtype"] == "<f8" and entry["shape"] == [4, 3]
    assert entry["file"] == f"arrays/dots-{entry['sha1'][:12]}.npz"
    with np.load(out / entry["file"], allow_pickle=False) as z:
        assert z.files == ["array"]
        assert z["array"].tolist() == np.arange(12.0).reshape(4, 3).tolist()
    assert sorted(f.name for f in out.iterdir()) == ["arrays", "project.json"]


def test_autosave_in_a_worker_thread_while_editing(tmp_path):
    """The GUI may autosave off its thread while edits go on: nothing breaks, the autosave loads
    and holds a snapshot taken between two edits."""
    import threading

    p = Project.new("threads")
    out = p.save(tmp_path / "threads")
    stop = threading.Event()
    errors = []

    def worker():
        try:
            while not stop.is_set():
                p.autosave(force=True)
        except Exception as err:  # pragma: no cover - reported below
            errors.append(err)

    t = threading.Thread(target=worker)
    t.start()
    for i in range(200):
        p.set_value("i", i)
        p.set_array("a", np.full(1000, i))
    stop.set()
    t.join()
    assert not errors
    r = Project.recover(out) if find_recovery(out) else Project.load(out)
    i = r.get_value("i", -1)
    assert i in range(-1, 200) and (i == -1 or int(r.get_array("a")[0]) in (i, i - 1, i + 1))
    p.autosave()
    r = Project.recover(out)
    assert r.same_content(p)
