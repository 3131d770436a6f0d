"""PySide6 widgets: main window, one module per tab, the timeline, the 3D viewer."""
