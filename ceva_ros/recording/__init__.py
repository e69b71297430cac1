"""
Bag recording and bag tools of the bench (rosbag2 bags that stock Jazzy tools open).

``Recorder`` records a graph in-process; ``RecorderProcess`` runs the ``bag_recorder``
executable in its own process; ``repair_bag`` writes a missing ``metadata.yaml`` after a crash;
``bag_info`` gives the summary ``ros2 bag info`` prints.
"""
