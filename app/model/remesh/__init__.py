"""SPEC step 2, remeshing: a scan (cylindrical range image or mesh) and its features -> the template fitted to it.
Takes a Scan and a Template; gives a fitted skin on the template topology, with per-landmark confidence.
"""
