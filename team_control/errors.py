"""Errors the command line maps to exit statuses (interfaces.md §3)."""


class BadInput(Exception):
    """An argument or input file is unusable: exit status 2, one line."""
