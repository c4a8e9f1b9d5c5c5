"""Geometry: rigid transforms, the pinhole camera, projection of circles and spheres to
ellipses, the moment features and their interaction matrices, the polynomial camera path, lens
distortion. Pure functions on numpy arrays; nothing here knows the simulator or the scene file.
"""
