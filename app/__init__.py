"""Viseme Studio: realistic 3D speech animation of faces.

Layers (imports only point down; ``tests/test_layering.py`` checks the order): ``app.model``
(numpy/scipy core, one folder per pipeline stage) -> ``app.capture`` (recordings, trackers; adds
OpenCV) -> ``app.io`` (file formats, project document) -> ``app.render`` (pyvista adapters) ->
``app.export`` (GLB, MP4, CSV, sequences) -> ``app.batch`` (batches on dask.distributed) ->
``app.views`` (PySide6 widgets) and ``app.cli`` (the command line, calling the same model code as
the GUI). README "Layout" lists every folder.
"""

from pathlib import Path

__version__ = "0.1.0"

#: Folder of the built-in data (template, viseme tables, emotions, icons).
RESOURCES = Path(__file__).resolve().parent.parent / "resources"
