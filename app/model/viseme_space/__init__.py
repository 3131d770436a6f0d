"""SPEC steps 4-6, Viseme Space: dots warped onto the template, 16 ICA components, visemes, personalisation.
Takes dot trajectories (ground truth or tracked takes) with phonemes; gives a VisemeSpace and VisemeSets.
"""
