"""
Warm start: after ``python -m ceva_ros.core.warmup`` a bench run compiles no plant kernel.

Every process gets a fresh ``NUMBA_CACHE_DIR`` of this module: the warm-up compiles the kernels
of ``ceva_ros.core.hydraulics`` into it, then other processes run short scenarios and report
what numba did for each kernel (its dispatchers' ``stats.cache_hits`` / ``cache_misses``, or
the cache log of ``NUMBA_DEBUG_CACHE=1``): loaded from the cache, never compiled. A second
warm-up then compiles nothing and takes well under a second beyond its imports.
"""

import json
import os
import re
import subprocess
import sys

import pytest

pytest.importorskip('numba')

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CEVA_BENCH = os.path.join(os.path.dirname(sys.executable), 'ceva-bench')

#: Offline scenarios: the nonlinear plant at a constant oil temperature and on a cold-start
#: ramp (closed loop), the linear plant; prints the kernels' cache hits and misses as JSON.
SCENARIOS = """
import json
from ceva_ros.core.bench import run_scenario, Scenario
from ceva_ros.core.warmup import cache_counts
for kw in ({'oil_temp_c': 30.0},
           {'oil_temp_c': -3.0, 'ramp_to_c': 40.0, 'ramp_s': 0.2,
            'controller': 'paper-sensorless'},
           {'model': 'linear', 'oil_temp_c': -3.0}):
    run_scenario(Scenario(cycles=2, **kw))
print(json.dumps(cache_counts()))
"""


def _run(cmd, env, timeout=120):
    res = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=timeout)
    assert res.returncode == 0, f'{cmd} exited {res.returncode}:\n{res.stdout}\n{res.stderr}'
    return res


def _warm_up(env):
    res = _run([sys.executable, '-m', 'ceva_ros.core.warmup'], env)
    lines = res.stdout.strip().splitlines()
    assert len(lines) == 1, res.stdout
    return lines[0]


@pytest.fixture(scope='module')
def warmed(tmp_path_factory):
    """Return the environment of a fresh numba cache and what the first warm-up printed."""
    cache = tmp_path_factory.mktemp('numba_cache')
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    for name in ('NUMBA_DISABLE_JIT', 'NUMBA_DEBUG_CACHE', 'CEVA_ROS_WARMUP'):
        env.pop(name, None)
    return env, str(cache), _warm_up(env)


def test_warm_up_compiles_into_the_cache(warmed):
    env, cache, line = warmed
    m = re.match(r'ceva_ros warm-up: compiled (\d+) plant kernel\(s\) into the numba cache '
                 r'(\S+) in ', line)
    assert m, line
    assert int(m.group(1)) >= 1
    assert m.group(2).startswith(cache), line
    assert any(f.endswith('.nbi') for f in os.listdir(m.group(2)))


def test_offline_scenarios_compile_nothing(warmed):
    env, cache, _ = warmed
    counts = json.loads(_run([sys.executable, '-c', SCENARIOS], env).stdout.strip()
                        .splitlines()[-1])
    compiled = {name: c for name, c in counts.items() if c['misses']}
    assert not compiled, f'compiled after the warm-up: {sorted(compiled)} ({cache})'
    assert counts.get('advance', {}).get('hits', 0) >= 1, counts
    assert all(c['cache_path'].startswith(cache) for c in counts.values()), counts


def test_node_graph_run_compiles_nothing(warmed):
    env, cache, _ = warmed
    env = dict(env, NUMBA_DEBUG_CACHE='1')
    res = _run([CEVA_BENCH, 'run', '--mode', 'lockstep', '--groups', 'one', '--cycles', '2',
                '--oil-temp', '30'], env)
    log = res.stdout + res.stderr
    saved = [ln for ln in log.splitlines() if ln.startswith('[cache] data saved')]
    assert not saved, 'the node graph compiled after the warm-up:\n' + '\n'.join(saved)
    loaded = [ln for ln in log.splitlines() if ln.startswith('[cache] data loaded')]
    assert loaded and all(cache in ln for ln in loaded), log[-3000:]


def test_warm_up_on_a_warm_cache_is_a_no_op(warmed):
    env, cache, _ = warmed
    line = _warm_up(env)
    m = re.match(r'ceva_ros warm-up: the numba cache (\S+) is warm: \d+ plant kernel\(s\) '
                 r'loaded in ([0-9.]+) s, nothing compiled$', line)
    assert m, line
    assert m.group(1).startswith(cache)
    assert float(m.group(2)) < 3.0, line
