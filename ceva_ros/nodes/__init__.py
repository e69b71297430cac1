"""
The bench's node executables, one thin node per block of Figure 11.

Each module has a ``main()`` (console script ``ros2 run ceva_ros <name>``) and a node class that
wraps one core object of ``ceva_ros.core`` with :class:`ceva_ros.ros.base_node.CevaNode`.
"""
