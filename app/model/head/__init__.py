"""SPEC step 1, the generic head template: the procedural head, its parts, feature points, jaw weights, dot layout.
Takes anthropometric parameters; gives a Template (one topology for every face, mm, y up, +z forward).
"""
