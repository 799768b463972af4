"""
The ROS 2 side of team_control: nodes, topic registry, message codecs (imports rclpy).

Nothing under :mod:`team_control.numerics` imports this package.
"""
