"""Scans for the Remesh stage: head meshes (OBJ/PLY/glTF) and cylindrical range images.
Takes files from scanners and apps; gives a Scan in mm, y up, +z forward.
"""
