"""
The world the team flies in.

Dynamics x' = Ax + Cu + w, wind fields, the team model and the MuJoCo quadrotors.
"""
