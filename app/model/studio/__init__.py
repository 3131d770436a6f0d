"""The simulated capture studio (ground truth, not the method): face population, articulation, action rigs, library.
Takes a template and a seed; gives reference persons with scans, textures and dot/skin ground truth for every take.
"""
