"""
The environment every ceva_ros process starts rclpy with (set before ``rclpy.init``).

* ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless set: DDS traffic stays on loopback.
* ``FASTRTPS_DEFAULT_PROFILES_FILE`` = the package's ``config/fastdds.xml`` unless set: the
  process's participant is dropped by its peers 3 s after its last announcement (Fast DDS's
  default is 20 s), so that a killed process's writers leave discovery 3 s after its death and
  a restarted process is not taken for a second writer beside its predecessor's ghost
  (docs/networking.md).

Both are defaults: a value the user set wins. :func:`config_dir` finds the package's
``config`` directory (the source tree, else the installed share directory).
"""

import os
from typing import MutableMapping, Optional

#: The participant lease of ``config/fastdds.xml`` (s): how long a dead process stays in
#: discovery (its writers are still counted by the graph that long).
DDS_LEASE_S = 3.0
DDS_PROFILE = 'fastdds.xml'


def config_dir() -> str:
    """Directory of the params files: the source tree's ``config``, else the installed one."""
    here = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(
        os.path.abspath(__file__)))), 'config')
    if os.path.isdir(here):
        return here
    try:
        from ament_index_python.packages import get_package_share_directory
        return os.path.join(get_package_share_directory('ceva_ros'), 'config')
    except Exception:  # pragma: no cover - neither a source tree nor an install
        return here


def dds_profile() -> Optional[str]:
    """Return the path of the package's Fast DDS profile, or None when it is not there."""
    path = os.path.join(config_dir(), DDS_PROFILE)
    return path if os.path.isfile(path) else None


def apply_defaults(env: Optional[MutableMapping[str, str]] = None) -> MutableMapping[str, str]:
    """Set the defaults of the module docstring in ``env`` (default ``os.environ``); return it."""
    env = os.environ if env is None else env
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    profile = dds_profile()
    if profile is not None:
        env.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE', profile)
    return env
