"""
Building blocks every layer uses.

Quadrature, sampled trajectories, BLAS threads, units on the wire, plain forms for digests.
"""
