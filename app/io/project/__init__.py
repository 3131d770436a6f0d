"""The project document: one name.vsproj folder (schema, atomic save, autosave) and what lives in it.
Takes a folder path; gives a Project with performances, characters, Viseme Space and the template reference.
"""
