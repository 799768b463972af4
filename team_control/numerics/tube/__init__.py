"""
The tube E(q(t), Q(t)) (paper eqs 1-7, 15-16).

Waypoints, the optimal and the constrained tube, obstacles, reach, the report.
"""
