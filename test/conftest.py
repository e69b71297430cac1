"""
Test-wide set-up: the networking rule and the ament index of the virtual environment.

Every rclpy process of the tests runs with LOCALHOST discovery and a ROS_DOMAIN_ID chosen for this
run (CI sets one; otherwise one is derived from the process id), so parallel runs never hear each
other and no DDS traffic leaves loopback.
"""

import os
import sys

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
# the package's Fast DDS profile, as its entry points use it (ceva_ros.ros.environment)
os.environ.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE', os.path.join(
    os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'config', 'fastdds.xml'))
_prefix = sys.prefix
if _prefix not in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
    os.environ['AMENT_PREFIX_PATH'] = os.pathsep.join(
        p for p in (_prefix, os.environ.get('AMENT_PREFIX_PATH', '')) if p)


import pytest  # noqa: E402


@pytest.fixture
def context():
    """Return a private rclpy Context for one test, shut down afterwards."""
    import rclpy
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)
