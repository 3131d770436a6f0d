"""pyvista adapters: one small class per thing drawn, fed from model objects; off-screen rendering
for previews and video.

Without an X display (a server, CI), off-screen rendering goes straight to EGL so VTK does not
first try, and complain about, a missing X server. Set ``VTK_DEFAULT_OPENGL_WINDOW`` yourself to
override.
"""

import os as _os

if not _os.environ.get("DISPLAY") and not _os.environ.get("WAYLAND_DISPLAY"):
    _os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
