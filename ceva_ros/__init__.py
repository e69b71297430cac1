"""ceva_ros: an emulated camless engine valve actuator (CEVA) test bench for ROS 2 Jazzy."""

__version__ = '0.1.0'
