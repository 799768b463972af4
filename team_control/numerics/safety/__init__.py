"""
The guarantees of eqs 12-14.

The safety filter, the team-fit checks, the watch, vehicle bounds, lead points and deadlock
rules.
"""
