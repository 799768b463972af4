"""
``team-control fly``: the processes of a flight, and what it leaves.

Their environment, following the flight (by /team/flight_status and /diagnostics, never
by log text) and the outputs written from its bag. It knows the nodes only by their
executable names.
"""
