"""Viseme Studio: realistic 3D speech animation of faces.

Layers (imports only point down): ``app.model`` (numpy/scipy core) -> ``app.capture``
(recordings, trackers; adds OpenCV) -> ``app.io`` (file formats, project document) ->
``app.render`` (pyvista adapters) -> ``app.views`` (PySide6 widgets). ``app.cli`` is the
command line and calls the same model code as the GUI.
"""

from pathlib import Path

__version__ = "0.1.0"

#: Folder of the built-in data (template, viseme tables, emotions, icons).
RESOURCES = Path(__file__).resolve().parent.parent / "resources"
