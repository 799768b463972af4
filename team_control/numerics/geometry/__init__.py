"""
Geometry of ellipsoids, balls and spheres.

Direction searches on the sphere, packings, ellipsoid distances and separations, and the
projection onto a ball cut by half-spaces.
"""
