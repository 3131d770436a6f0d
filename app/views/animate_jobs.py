"""The Animate tab's long work (run in workers, Qt-free functions) and its shortcut list."""

from __future__ import annotations

SHORTCUTS = (
    ("Space", "Play / pause"), ("Left / Right", "One frame back / on"),
    ("Shift+Left / Shift+Right", "Ten frames back / on"), ("Home / End", "First / last frame"),
    ("L", "Loop the selected visemes (again: no loop)"), ("F", "Fit the whole performance"),
    ("Delete", "Delete the selected emotion keys, or put the selected visemes back as "
               "generated"),
    ("Ctrl+C / Ctrl+V", "Copy a viseme's edit (position, viseme, weight) / paste it on the "
                        "selected visemes"),
    ("Wheel / Shift+wheel", "Zoom / pan the timeline"), ("Shift+drag on the ruler",
                                                          "Set the loop range"),
    ("Double-click an emotion lane", "Add a key there"),
)


def generate_job(*, text, phonemes, audio, transcript, fps, name, character, rig, project,
              progress=None):
    """Worker: a new performance and, when not loaded yet, the rig it plays on."""
    from app.io.performance_rig import load_rig, new_performance
    from app.model.common.progress import sub_progress

    doc = new_performance(name, text=text, phonemes=phonemes, audio=audio, transcript=transcript,
                          fps=fps, character=character, progress=sub_progress(progress, 0.0, 0.5))
    if rig is None:
        rig = load_rig(project, character, progress=sub_progress(progress, 0.5, 1.0))
    return doc, rig


def load_rig_job(project, character, progress=None):
    from app.io.performance_rig import load_rig

    return load_rig(project, character, progress=progress)


def export_job(rig, doc, path, progress=None):
    from app.export import export_clip

    clip = rig.bake(doc)
    return export_clip(clip, path, progress=progress)
