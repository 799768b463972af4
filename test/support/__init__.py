"""Helpers the tests share (no test file imports another; fixtures live in conftest.py)."""
