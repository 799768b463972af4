"""
The team's LQ problem and its solutions (paper eqs 8-11, 17-30).

The problem, backward sweeps, sampled-data and Euler gains, structured plans.
"""
