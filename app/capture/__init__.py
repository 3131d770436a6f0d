"""Recordings and trackers: frame sources, dot detection, KLT with neighbour help, gap filling,
3D lifting, marker formats. May use OpenCV; never Qt or VTK."""
