"""
Pure core of the CEVA bench: plain Python/numpy, no ROS imports.

Every block has explicit state, takes ``dt`` (the period) as an argument and never reads a clock.
"""
