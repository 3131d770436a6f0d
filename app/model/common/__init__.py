"""Shared by every stage: progress and cancellation, undoable command objects, mesh normals.
Takes arrays and callbacks; gives small helpers, no stage logic.
"""
