"""The command line: every command has --help; problems give one line and exit code 2."""

from __future__ import annotations

import subprocess
import sys

import pytest

from app.cli import build_parser, main


def _subcommands() -> list[str]:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return sorted(sub.choices)


def test_commands_listed():
    names = _subcommands()
    for expected in ("gui", "project", "library", "transcribe", "render-template"):
        assert expected in names


@pytest.mark.parametrize("name", _subcommands())
def test_every_command_has_help(name, capsys):
    with pytest.raises(SystemExit) as exc:
        main([name, "--help"])
    assert exc.value.code == 0
    assert "usage: viseme-studio " + name in capsys.readouterr().out


def test_gui_without_display_is_a_clear_error(monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.delenv("QT_QPA_PLATFORM", raising=False)
    assert main([]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("viseme-studio: error:") and "xvfb-run" in err
    assert len(err.splitlines()) == 1


def test_console_script_entry_point_runs():
    out = subprocess.run([sys.executable, "-m", "app.cli", "--version"], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.startswith("viseme-studio ")


def test_help_does_not_import_qt_or_vtk():
    """--help must stay fast and headless: no GUI or VTK modules loaded."""
    code = ("import sys\nfrom app.cli import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "bad = [m for m in sys.modules if m.split('.')[0] in ('PySide6', 'vtkmodules', 'pyvista')]\n"
            "print(','.join(bad), file=sys.stderr)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0
    assert out.stderr.strip() == ""
