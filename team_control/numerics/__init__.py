"""
Pure numerics of team_control (numpy/scipy only; never imports rclpy).

The offline ``team-control simulate`` and the ROS nodes share these modules, so the
mathematics is written once.
"""
