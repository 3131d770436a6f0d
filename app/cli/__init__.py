"""The command line: ``viseme-studio COMMAND``, one module per command group (see app/cli/main.py).
Takes arguments; gives the same model, capture, io, render and export calls as the GUI, headless.
"""

from app.cli.main import build_parser, main

__all__ = ["build_parser", "main"]
