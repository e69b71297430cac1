"""
The ``bench`` layout across two hosts: two network namespaces joined by a veth pair.

The emulated hardware (plant emulator and detectors) runs in one namespace, the MicroAutoBox
side (identifier, timing controller, ECU) and the harness in the other, as on the paper's bench
(Figure 12). Both namespaces are created by the test and hold only their loopback and their
end of the pair (10.254.x.y/30, private); discovery is SUBNET inside them and DDS goes over UDP
only (``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``: no shared memory between the two "hosts"). A
lockstep scenario must give results identical to the ``one`` layout. Skipped (with the reason)
where network namespaces cannot be made.
"""

import json
import os
import shutil
import subprocess
import sys

from ceva_ros.core.bench import Scenario
from ceva_ros.harness import run_graph
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
KEYS = ('opening_error_ms', 'closing_error_ms', 'opening_elapsed_ms', 'closing_elapsed_ms', 'K',
        'b_hat', 'landing_velocity_mps')

SCRIPT = """
import json, sys
from ceva_ros.core.bench import Scenario
from ceva_ros.harness import run_graph
sc = Scenario(oil_temp_c=-3.0, cycles=3, controller='paper-sensorless')
report = run_graph(sc, 'lockstep', 'bench', namespace='/mm', discovery_timeout_s=60.0,
                   prefixes={'hardware': sys.argv[1].split()})
json.dump(report['cycles'], open(sys.argv[2], 'w'), default=float)
"""


def _ip(*args, check=True):
    return subprocess.run(['ip', *args], capture_output=True, text=True, check=check)


@pytest.fixture
def two_hosts():
    """Two network namespaces joined by a veth pair; yields their names; removed afterwards."""
    if shutil.which('ip') is None:
        pytest.skip('iproute2 (ip) is not installed')
    tag = str(os.getpid() % 100000)
    hw, mab = f'ceva-hw-{tag}', f'ceva-mab-{tag}'
    net = f'10.254.{os.getpid() % 250}'
    probe = _ip('netns', 'add', hw, check=False)
    if probe.returncode != 0:
        pytest.skip(f'network namespaces not permitted here: {probe.stderr.strip()}')
    try:
        _ip('netns', 'add', mab)
        _ip('link', 'add', f'cva{tag}', 'netns', hw, 'type', 'veth', 'peer', 'name',
            f'cvb{tag}', 'netns', mab)
        ends = ((hw, f'cva{tag}', f'{net}.1/30'), (mab, f'cvb{tag}', f'{net}.2/30'))
        for ns, dev, addr in ends:
            _ip('-n', ns, 'link', 'set', 'lo', 'up')
            _ip('-n', ns, 'addr', 'add', addr, 'dev', dev)
            _ip('-n', ns, 'link', 'set', dev, 'up', 'multicast', 'on')
            _ip('-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', dev)
        yield hw, mab
    finally:
        for ns in (hw, mab):
            _ip('netns', 'del', ns, check=False)


def test_bench_layout_across_two_hosts_equals_one_process(two_hosts, tmp_path):
    hw, mab = two_hosts
    sc = Scenario(oil_temp_c=-3.0, cycles=3, controller='paper-sensorless')
    local = run_graph(sc, 'lockstep', 'one', namespace='/mm1')['cycles']
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET',
               FASTDDS_BUILTIN_TRANSPORTS='UDPv4', PYTHONPATH=ROOT)
    # the entry points' profile for SUBNET (config/fastdds_network.xml), not the tests' own
    # loopback one
    env.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)
    out = tmp_path / 'cycles.json'
    script = tmp_path / 'run.py'
    script.write_text(SCRIPT)
    p = subprocess.run(['ip', 'netns', 'exec', mab, sys.executable, str(script),
                        f'ip netns exec {hw}', str(out)], env=env, capture_output=True,
                       text=True, timeout=240)
    assert p.returncode == 0, p.stderr[-3000:]
    remote = json.loads(out.read_text())
    assert len(remote) == len(local) == 3
    for a, b in zip(remote, local):
        for k in KEYS:  # exact (NaN only where the other is NaN too)
            assert a[k] == b[k] or (a[k] != a[k] and b[k] != b[k]), (a['cycle'], k)
