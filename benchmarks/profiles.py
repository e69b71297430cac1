"""
The Fast DDS profiles the transport benchmarks compare, as files every process of a run reads.

With ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` rmw_fastrtps gives each participant shared
memory and UDP and ignores ``FASTDDS_BUILTIN_TRANSPORTS`` and a profile's transports, so the
transport of the data between processes is chosen by the endpoints' locators:

* ``udp``: ``config/fastdds.xml`` as it is (every endpoint announces a UDPv4 127.0.0.1
  locator only), the product's default;
* ``shm``: the same profile without its ``defaultUnicastLocatorList``, so that endpoints
  announce Fast DDS's default locators and processes on one machine use shared memory.

Select one for the processes a run starts with ``use(name)``.
"""

import os
import re
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PROFILE = os.path.join(ROOT, 'config', 'fastdds.xml')
NAMES = ('shm', 'udp')
_made = {}


def path(name: str) -> str:
    """Return the profile file of ``name`` (``shm`` is written once to a temporary file)."""
    if name == 'udp':
        return PROFILE
    if name != 'shm':
        raise ValueError(f'unknown profile {name!r}: one of {", ".join(NAMES)}')
    if name not in _made:
        with open(PROFILE) as f:
            text = f.read()
        text, n = re.subn(r'\s*<defaultUnicastLocatorList>.*?</defaultUnicastLocatorList>', '',
                          text, flags=re.S)
        assert n == 1, 'config/fastdds.xml has no defaultUnicastLocatorList'
        fd, out = tempfile.mkstemp(prefix='ceva-shm-', suffix='.xml')
        with os.fdopen(fd, 'w') as f:
            f.write(text)
        _made[name] = out
    return _made[name]


def use(name: str) -> None:
    """Make the processes started from now on read the profile ``name``."""
    os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = path(name)
    os.environ.pop('FASTDDS_BUILTIN_TRANSPORTS', None)


LABELS = {'shm': 'shared memory', 'udp': 'UDP loopback (default)'}
