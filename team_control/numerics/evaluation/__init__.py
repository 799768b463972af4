"""
What a flight is worth.

The cost J (eq 8), the metrics of metrics.json, stalls.
"""
