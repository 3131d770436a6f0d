"""SPEC step 3, Face Space: faces on one topology as points of a PCA space with gender and age directions.
Takes fitted faces; gives a FaceSpace (sliders, projection of new faces) and Characters ready to speak.
"""
