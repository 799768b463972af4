"""
team_control: optimal team control in a moving virtual ellipsoid.

Dang et al. 2022, corrected.
"""

__version__ = '0.1.0'
