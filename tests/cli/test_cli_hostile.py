"""The command line with hostile arguments: one line on stderr and exit code 2, never a
traceback (output paths that are folders, below a file, in /proc or devices; out-of-range
numbers; blank names; file names with line breaks)."""

from __future__ import annotations

import os

import pytest

from app.cli import main


def _run(capsys, argv) -> str:
    try:
        code = main([str(a) for a in argv])
    except SystemExit as e:  # argparse refuses a bad argument
        code = e.code
    err = capsys.readouterr().err.strip()
    assert code == 2, (code, err)
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines and lines[-1].startswith(("viseme-studio: error:", "usage:")) or \
        "error:" in lines[-1], err
    assert len([ln for ln in lines if "error" in ln]) == 1, err
    return lines[-1]


@pytest.fixture
def tsv(tmp_path):
    p = tmp_path / "in.tsv"
    p.write_text("start\tend\tphone\n0\t0.2\tsil\n0.2\t0.4\tAA\n0.4\t0.5\tB\n")
    return p


@pytest.mark.parametrize("flag", ["--out", "--tsv-out", "--phones-out"])
def test_output_paths_that_cannot_be_written(tmp_path, capsys, tsv, flag):
    folder = tmp_path / "folder"
    folder.mkdir()
    afile = tmp_path / "afile"
    afile.write_text("x")
    for target in (folder, afile / "below.json", "/proc/viseme-test.json"):
        msg = _run(capsys, ["transcribe", "--tsv", tsv, "--quiet", flag, target])
        assert str(target) in msg or "cannot" in msg, msg
    assert afile.read_text() == "x" and list(folder.iterdir()) == []


def test_a_device_is_never_replaced(tmp_path, capsys, tsv):
    link = tmp_path / "full"
    link.symlink_to("/dev/full")
    msg = _run(capsys, ["transcribe", "--tsv", tsv, "--quiet", "--out", link])
    assert "not a regular file" in msg
    assert os.path.islink(link) and os.path.exists("/dev/full")


@pytest.mark.parametrize("argv", [
    ["render-template", "--out", "x.png", "--size", "-5", "-5"],
    ["render-template", "--out", "x.png", "--size", "100000000", "5"],
    ["render-template", "--out", "x.png", "--jaw-open", "nan"],
    ["library", "build", "--seed", "-1"],
    ["library", "render", "--take", "-5"],
    ["library", "export-scan", "--out", "x.npz", "--angles", "100000000"],
    ["transcribe", "--tsv", "x.tsv", "--bilabial-lead", "inf"],
])
def test_out_of_range_numbers(capsys, argv):
    _run(capsys, argv)


def test_blank_project_name(tmp_path, capsys):
    msg = _run(capsys, ["project", "new", tmp_path / "p", "--name", "   "])
    assert "blank" in msg and not (tmp_path / "p.vsproj").exists()


def test_file_names_with_line_breaks_give_one_line(tmp_path, capsys):
    bad = tmp_path / "two\nlines.tsv"
    bad.write_text("not\ta\ttable\n")
    _run(capsys, ["transcribe", "--tsv", bad, "--quiet"])
    _run(capsys, ["transcribe", "--textgrid", tmp_path / "no\nsuch.TextGrid", "--quiet"])
