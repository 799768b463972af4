"""
The controller's core without ROS: pose book, step clock, lost watch, decision, schedulers.

ros/controller_node.py feeds it decoded messages and publishes what it answers; the
rules are tested here on a fake clock (test/control/test_core.py).
"""
