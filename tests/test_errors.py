"""read_json_file: every way a JSON file can be wrong names the file (and the line)."""

from __future__ import annotations

import pytest

from app.errors import InputFileError, read_json_file


def test_reads_json(tmp_path):
    p = tmp_path / "a.json"
    p.write_text('{"x": [1, 2]}', encoding="utf-8")
    assert read_json_file(p) == {"x": [1, 2]}


@pytest.mark.parametrize("content, expect", [
    (None, "needs camera.json"),
    (b"\x89PNG\r\n\x1a\n\xff\xfe", "cannot read"),
    (b'{\n  "x": 1,\n  "y": \n', "a.json:4: invalid JSON"),
])
def test_errors_name_the_file(tmp_path, content, expect):
    p = tmp_path / "a.json"
    if content is not None:
        p.write_bytes(content)
    with pytest.raises(InputFileError) as err:
        read_json_file(p, missing="missing: a recording folder needs camera.json")
    assert str(p) in str(err.value) and expect in str(err.value)
