"""
The records of a run or a flight, without rclpy.

The bag reader, the run directory, trajectory.csv, the plan file and the figures.
"""
