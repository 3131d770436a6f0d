"""Errors say what the user can do (issue 25, item 16): a text file named .glb is "not a GLB
file", not "invalid JSON"; a project folder one may not write to says so and points to Save
As, not "cannot lock the project"."""

from __future__ import annotations

import errno
import os

import pytest

from app.errors import InputFileError, UserError


def test_a_text_file_named_glb(tmp_path):
    from app.io.scans.load import load_any_scan

    f = tmp_path / "head.glb"
    f.write_text("v 0 0 0\nv 1 0 0\nf 1 2 3\n")        # an OBJ, renamed
    with pytest.raises(InputFileError) as err:
        load_any_scan(f)
    msg = str(err.value)
    assert "head.glb" in msg and "not a GLB file" in msg and "JSON" not in msg
    assert ".obj" in msg                                  # what to do instead


def test_saving_where_one_may_not_write(tmp_path, monkeypatch):
    from app.io.project import folder
    from app.io.project.document import Project

    real_open = os.open

    def refuse(path, *a, **k):                           # as in a read-only folder (the tests
        if str(path).endswith(".lock"):                  # may run as root, who writes anyway)
            raise PermissionError(errno.EACCES, "Permission denied", str(path))
        return real_open(path, *a, **k)

    monkeypatch.setattr(folder.os, "open", refuse)
    with pytest.raises(UserError) as err:
        Project.new("x").save(tmp_path / "x.vsproj")
    msg = str(err.value)
    assert "not writable" in msg and "Save As" in msg and "lock" not in msg
