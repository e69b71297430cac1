"""
The environment every ceva_ros process starts rclpy with (set before ``rclpy.init``).

* ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless set: DDS traffic stays on loopback.
* ``FASTRTPS_DEFAULT_PROFILES_FILE`` = the package's ``config/fastdds.xml`` unless set (with a
  discovery range other than ``LOCALHOST`` and ``OFF``: ``config/fastdds_network.xml``). Both
  drop a process's participant 3 s after its last announcement (Fast DDS's default is 20 s),
  so that a killed process's writers leave discovery 3 s after its death and a restarted
  process is not taken for a second writer beside its predecessor's ghost. On one machine the
  data between processes goes over UDP on loopback, not shared memory, so that a process
  frozen or killed inside Fast DDS's shared-memory mutex cannot stop its peers' sample loops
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
#: The profile for a discovery range past the machine (``SUBNET``, ``SYSTEM_DEFAULT``).
DDS_NETWORK_PROFILE = 'fastdds_network.xml'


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


def dds_profile(discovery_range: str = 'LOCALHOST') -> Optional[str]:
    """
    Return the package's Fast DDS profile for ``discovery_range``, or None if it is missing.

    ``SUBNET`` and ``SYSTEM_DEFAULT`` (and an empty value, which rcl reads as its default
    range) reach other hosts, whose peers could not answer a loopback locator:
    ``config/fastdds_network.xml``. Every other value keeps the traffic on the machine (rcl
    reads an unknown one as ``LOCALHOST``): ``config/fastdds.xml``, user data over UDP on
    loopback.
    """
    local = discovery_range.strip().upper() not in ('SUBNET', 'SYSTEM_DEFAULT', '')
    path = os.path.join(config_dir(), DDS_PROFILE if local else DDS_NETWORK_PROFILE)
    return path if os.path.isfile(path) else None


def apply_defaults(env: Optional[MutableMapping[str, str]] = None) -> MutableMapping[str, str]:
    """Set the defaults of the module docstring in ``env`` (default ``os.environ``); return it."""
    env = os.environ if env is None else env
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    profile = dds_profile(env['ROS_AUTOMATIC_DISCOVERY_RANGE'])
    if profile is not None:
        env.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE', profile)
    return env
