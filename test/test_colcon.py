"""
The package as a ROS 2 user gets it: ``colcon build``, the ament index and ``ros2 run``.

Builds a copy of the source tree with colcon (colcon-core, colcon-ros, colcon-python-setup-py)
into a temporary workspace, checks the installed layout of an ament_python package (executables
in ``lib/ceva_ros``, ``package.xml`` and ``config/*.yaml`` in ``share/ceva_ros``, the ament index
marker), resolves the node executables the way ``ros2 run ceva_ros <exe>`` does
(``get_package_prefix`` + ``lib/<pkg>/<exe>``), starts them with the installed config YAML and
sees them publish, and that the build (plain and ``--symlink-install``) compiled the plant's
numba kernels into the cache of the copy it runs (a first start compiles nothing). LOCALHOST
discovery and the run's ROS_DOMAIN_ID come from test/conftest.py;
waits are bounded, no sleeps.
"""

import json
import os
from pathlib import Path
import shutil
import signal
import stat
import subprocess
import sys

from ceva_ros.nodes.registry import EXECUTABLES
from ceva_ros.ros import topics
from ceva_ros.ros.timesource import spin_until
import pytest
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG = 'ceva_ros'

#: The node executables of setup.py (``ros2 run ceva_ros <name>``): the node registry's.
NODE_EXECUTABLES = tuple(n for n in EXECUTABLES if n != 'ceva-bench')

#: Not part of the package source: environments, colcon output, caches.
IGNORED = ('.venv', 'build', 'install', 'log', 'out', '.git', '__pycache__', '*.egg-info',
           '.pytest_cache', '*.pyc')

#: First message of a freshly started process: start-up plus discovery (several seconds).
FIRST_MESSAGE_TIMEOUT_S = 20.0


def _require_colcon():
    for module in ('colcon_core', 'colcon_ros', 'colcon_python_setup_py', 'catkin_pkg'):
        pytest.importorskip(module, reason=f'{module} is not installed in this test '
                            'environment (pip install colcon-core colcon-ros '
                            'colcon-python-setup-py catkin_pkg)')


def _source_files():
    """Return the package's source files relative to ROOT (git's view if it has one)."""
    if shutil.which('git') and os.path.isdir(os.path.join(ROOT, '.git')):
        out = subprocess.run(
            ['git', 'ls-files', '-z', '--cached', '--others', '--exclude-standard'],
            cwd=ROOT, capture_output=True, check=True).stdout.decode()
        files = [f for f in out.split('\0') if f and os.path.isfile(os.path.join(ROOT, f))]
        if 'setup.py' in files:
            return files
    return None


def _copy_source(dest):
    """Copy the package source (not the venv or colcon output) into ``dest``."""
    files = _source_files()
    if files is None:
        shutil.copytree(ROOT, dest, ignore=shutil.ignore_patterns(*IGNORED))
        return
    for rel in files:
        target = os.path.join(dest, rel)
        os.makedirs(os.path.dirname(target), exist_ok=True)
        shutil.copy2(os.path.join(ROOT, rel), target)


def _colcon_build(base, *options):
    """Build a copy of the package with colcon in ``base``; return the ``build`` directory."""
    _require_colcon()
    ws = base / 'ws'
    _copy_source(str(ws / 'src' / PKG))
    env = dict(os.environ, COLCON_HOME=str(base / 'colcon_home'))
    # The build needs no other prefix; the venv's has no local_setup.* (colcon would warn).
    env.pop('AMENT_PREFIX_PATH', None)
    env.pop('COLCON_DEFAULTS_FILE', None)
    cmd = [sys.executable, '-c', 'import sys; from colcon_core.command import main; '
           'sys.exit(main())', '--log-base', str(base / 'log'), 'build', '--base-paths', 'src',
           '--build-base', str(base / 'build'), '--install-base', str(base / 'install'),
           '--event-handlers', 'console_direct-', *options]
    res = subprocess.run(cmd, cwd=ws, env=env, capture_output=True, text=True, timeout=180)
    assert res.returncode == 0, f'colcon build failed:\n{res.stdout}\n{res.stderr}'
    assert f'Finished <<< {PKG}' in res.stdout, res.stdout + res.stderr
    return base / 'build'


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory):
    """Build the package with colcon once; return the workspace's ``install`` directory."""
    base = tmp_path_factory.mktemp('colcon')
    _colcon_build(base)
    return base / 'install'


def _site_packages(prefix):
    """Return colcon's ``lib/pythonX.Y/site-packages`` of an isolated install prefix."""
    ver = f'python{sys.version_info.major}.{sys.version_info.minor}'
    return os.path.join(str(prefix), 'lib', ver, 'site-packages')


def _installed_env(prefix):
    """Return os.environ with the installed package first on AMENT_PREFIX_PATH and PYTHONPATH."""
    env = dict(os.environ)
    env['AMENT_PREFIX_PATH'] = os.pathsep.join((prefix, sys.prefix))
    env['PYTHONPATH'] = os.pathsep.join(
        p for p in (_site_packages(prefix), os.environ.get('PYTHONPATH', '')) if p)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'  # the networking rule, no exceptions
    assert env.get('ROS_DOMAIN_ID'), 'test/conftest.py sets ROS_DOMAIN_ID for the run'
    return env


def _console_scripts(entry_points_txt):
    scripts, group = set(), None
    for line in entry_points_txt.read_text().splitlines():
        line = line.strip()
        if line.startswith('['):
            group = line.strip('[]')
        elif line and group == 'console_scripts':
            scripts.add(line.split('=')[0].strip())
    return scripts


def test_installed_layout(colcon_install):
    prefix = colcon_install / PKG
    lib = prefix / 'lib' / PKG
    for exe in NODE_EXECUTABLES + ('ceva-bench',):
        path = lib / exe
        assert path.is_file(), f'{path} not installed'
        assert path.stat().st_mode & stat.S_IXUSR, f'{path} not executable'
    # Every console script setup.py declares is installed where ros2 run looks.
    eggs = list(Path(_site_packages(prefix)).glob('ceva_ros-*-info'))
    assert len(eggs) == 1, eggs
    scripts = _console_scripts(eggs[0] / 'entry_points.txt')
    assert set(NODE_EXECUTABLES) <= scripts
    assert all((lib / s).is_file() for s in scripts)
    share = prefix / 'share' / PKG
    assert (share / 'package.xml').read_text() == (Path(ROOT) / 'package.xml').read_text()
    source = sorted(p.name for p in (Path(ROOT) / 'config').glob('*.yaml'))
    assert sorted(p.name for p in (share / 'config').glob('*.yaml')) == source and source
    for name in source:
        assert (share / 'config' / name).read_text() == (Path(ROOT) / 'config' / name).read_text()
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PKG).is_file()
    assert (Path(_site_packages(prefix)) / PKG / 'nodes' / 'plant_emulator.py').is_file()


def test_ament_index_resolves_installed_package(colcon_install, tmp_path, monkeypatch):
    from ament_index_python.packages import (
        get_package_prefix, get_package_share_directory, get_packages_with_prefixes)
    prefix = str(colcon_install / PKG)
    monkeypatch.setenv('AMENT_PREFIX_PATH', os.pathsep.join((prefix, sys.prefix)))
    assert os.path.samefile(get_package_prefix(PKG), prefix)
    assert os.path.samefile(get_package_share_directory(PKG),
                            os.path.join(prefix, 'share', PKG))
    assert PKG in get_packages_with_prefixes()
    # The wheels' own index (message packages) is still found through the venv prefix.
    assert os.path.isdir(get_package_share_directory('sensor_msgs'))
    # A Python of the installed environment imports the installed copy, not the source tree.
    res = subprocess.run(
        [sys.executable, '-c', 'import ceva_ros; print(ceva_ros.__file__)'],
        env=_installed_env(prefix), cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert os.path.realpath(res.stdout.strip()).startswith(os.path.realpath(prefix)), res.stdout


#: A short cold start of the offline bench; prints where hydraulics.py is imported from and
#: the plant kernels' numba cache hits and misses.
_FIRST_START = ('import json\n'
                'from ceva_ros.core import hydraulics\n'
                'from ceva_ros.core.bench import run_scenario, Scenario\n'
                'from ceva_ros.core.warmup import cache_counts\n'
                'run_scenario(Scenario(cycles=2, oil_temp_c=-3.0, ramp_to_c=40.0, ramp_s=0.2))\n'
                'print(json.dumps([hydraulics.__file__, cache_counts()]))\n')


def _assert_starts_warm(env, cwd, package_root):
    """Run :data:`_FIRST_START` on the copy in ``package_root``: kernels load, none compiles."""
    env = dict(env)
    env.pop('NUMBA_DEBUG_CACHE', None)
    res = subprocess.run([sys.executable, '-c', _FIRST_START], env=env, cwd=cwd,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    source, counts = json.loads(res.stdout.strip().splitlines()[-1])
    assert os.path.abspath(source).startswith(os.path.abspath(package_root)), source
    compiled = {name: c for name, c in counts.items() if c['misses']}
    assert not compiled, f'the built plant compiled on its first start: {sorted(compiled)}'
    assert counts.get('advance', {}).get('hits', 0) >= 1, counts


def test_build_warms_the_plant_kernels(colcon_install, tmp_path):
    pytest.importorskip('numba')
    prefix = str(colcon_install / PKG)
    _assert_starts_warm(_installed_env(prefix), tmp_path, _site_packages(prefix))


def test_symlink_install_build_warms_the_plant_kernels(tmp_path):
    pytest.importorskip('numba')
    build = _colcon_build(tmp_path, '--symlink-install') / PKG
    # what colcon's environment hook of a --symlink-install build puts first on PYTHONPATH
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        p for p in (str(build), os.environ.get('PYTHONPATH', '')) if p))
    _assert_starts_warm(env, tmp_path, build)


def _ros2_run(pkg, exe, params_file, log_path, env, *ros_args):
    """Start ``exe`` as ``ros2 run pkg exe --ros-args --params-file params_file ...`` does."""
    from ament_index_python.packages import get_package_prefix
    path = os.path.join(get_package_prefix(pkg), 'lib', pkg, exe)
    assert os.access(path, os.X_OK), path
    log = open(log_path, 'w')
    try:
        return subprocess.Popen([path, '--ros-args', '--params-file', params_file, *ros_args],
                                env=env, cwd=os.path.dirname(log_path), stdout=log,
                                stderr=subprocess.STDOUT)
    finally:
        log.close()


def test_ros2_run_executables_publish(colcon_install, tmp_path, monkeypatch):
    from ament_index_python.packages import get_package_share_directory
    prefix = str(colcon_install / PKG)
    env = _installed_env(prefix)
    monkeypatch.setenv('AMENT_PREFIX_PATH', env['AMENT_PREFIX_PATH'])
    config = os.path.join(get_package_share_directory(PKG), 'config')
    assert config.startswith(prefix)
    ns = '/colcon_test'
    runs = {  # executable -> (params file, topic key, its channel names)
        'hardware': ('plant_emulator.yaml', 'valve_state', topics.VALVE_STATE_CHANNELS),
        'ecu_timing_generator': ('ecu_timing_generator.yaml', 'ecu_desired',
                                 topics.ECU_DESIRED_CHANNELS),
    }
    procs, logs = {}, {}
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = EventsExecutor(context=ctx)
    node = Node('colcon_test_listener', context=ctx, namespace=ns)
    got = {exe: [] for exe in runs}
    for exe, (_, key, _) in runs.items():
        t = topics.topic(key)
        node.create_subscription(t.msg_type, t.name, got[exe].append, t.sub_qos())
    ex.add_node(node)
    try:
        for exe, (yaml_name, _, _) in runs.items():
            logs[exe] = tmp_path / f'{exe}.log'
            procs[exe] = _ros2_run(PKG, exe, os.path.join(config, yaml_name), logs[exe], env,
                                   '-r', f'__ns:={ns}')

        def ready():
            return all(len(g) >= 20 for g in got.values()) or any(
                p.poll() is not None for p in procs.values())
        spin_until(ex, ready, FIRST_MESSAGE_TIMEOUT_S + 10.0)
        for exe, p in procs.items():
            assert p.poll() is None, f'{exe} exited {p.returncode}:\n{logs[exe].read_text()}'
            assert len(got[exe]) >= 20, (
                f'{exe}: {len(got[exe])} messages on {ns}/{topics.topic(runs[exe][1]).name}\n'
                f'{logs[exe].read_text()}')
            msgs = got[exe]
            assert list(msgs[-1].name) == list(runs[exe][2])
            stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in msgs]
            assert all(b > a for a, b in zip(stamps, stamps[1:])), f'{exe}: stamps not rising'
        # The plant rests seated without servo commands: lift 0 within 1 um, seated flag 1.
        last = got['hardware'][-1]
        names = list(last.name)
        assert abs(last.position[names.index('valve')]) < 1e-6
        assert last.position[names.index('seated')] == 1.0
        for exe, p in procs.items():
            p.send_signal(signal.SIGTERM)
        for exe, p in procs.items():
            assert p.wait(timeout=15) == 0, f'{exe}:\n{logs[exe].read_text()}'
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
