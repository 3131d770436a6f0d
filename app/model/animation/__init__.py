"""SPEC steps 8-10, animation: spline trajectories with attraction, emotions, the performance, edits, playback.
Takes viseme instances, a Viseme Space and a character; gives an AnimationClip (skins per frame) and its metrics.
"""
