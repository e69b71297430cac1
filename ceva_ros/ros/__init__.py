"""
ROS 2 layer of the bench: topic map, parameters, the common node shell and the lockstep clock.

Everything here imports rclpy; the algorithms live in ``ceva_ros.core`` (no rclpy).
"""
