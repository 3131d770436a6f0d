"""Numerical core: template, remeshing, Face Space, Viseme Space, transcription, trajectories,
emotions, evaluation metrics. Pure functions and small dataclasses on numpy arrays.

Never imports Qt or VTK (``tests/test_layering.py`` enforces it).
"""
