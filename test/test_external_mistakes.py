"""
An external node that cannot work with the bench is named within seconds, not after a timeout.

The example controller (``examples/fixed_advance_controller.py``) is started by the test, as a
user starts it, with one mistake each time: another namespace, the other time mode, another
sample time. The bench must name the mistake and how to fix it well before its discovery
timeout (120 s, as ``ceva-bench run`` gives an external node).
"""

import os
import subprocess
import sys
import time

from ceva_ros.core.bench import Scenario
from ceva_ros.harness import Graph
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLE = os.path.join(ROOT, 'examples', 'fixed_advance_controller.py')
TIMEOUT_S = 120.0  # the discovery timeout ceva-bench run gives an external node
NAMED_WITHIN_S = 20.0  # start-up of the bench and the example on a loaded machine included


@pytest.mark.parametrize('mode, args, text', [
    ('lockstep', ['-r', '__ns:=/elsewhere', '-p', 'lockstep:=true'],
     'runs in namespace /elsewhere, the bench in /ext_ns'),
    ('lockstep', ['-r', '__ns:=/ext_ns'], 'lockstep (start it -p lockstep:=true)'),
    ('realtime', ['-r', '__ns:=/ext_ns', '-p', 'lockstep:=true'],
     'runs lockstep, the bench realtime (start it without -p lockstep:=true)'),
    ('lockstep', ['-r', '__ns:=/ext_ns', '-p', 'lockstep:=true', '-p', 'Ts:=0.002'],
     'has Ts 0.002 s, the bench 0.001 s'),
])
def test_an_external_node_s_mistake_is_named_within_seconds(mode, args, text):
    sc = Scenario(oil_temp_c=40.0, cycles=60, controller='open-loop')
    user = subprocess.Popen([sys.executable, EXAMPLE, '--ros-args'] + args,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    try:
        with pytest.raises(RuntimeError) as err:
            with Graph(sc, mode, 'one', namespace='/ext_ns',
                       external={'timing_controller': None},
                       discovery_timeout_s=TIMEOUT_S) as g:
                g.run(timeout_s=TIMEOUT_S)
        took = time.monotonic() - t0
    finally:
        user.terminate()
        user.wait(10)
    assert 'an external node does not fit the bench' in str(err.value)
    assert text in str(err.value), str(err.value)
    assert took < NAMED_WITHIN_S, took
