"""
Geometry of ellipsoids, balls and spheres.

Direction searches on the sphere, packings, ellipsoid distances and separations.
"""
