"""ament_python set-up of ceva_ros."""

from glob import glob
import os
import runpy
import subprocess
import sys

from setuptools import find_packages, setup
from setuptools.command.develop import develop
from setuptools.command.install import install

package_name = 'ceva_ros'

# Console scripts (``ros2 run ceva_ros <name>``) from the one node registry, read without
# importing the package (nothing of ROS is needed to install it).
_registry = runpy.run_path(os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                        'ceva_ros', 'nodes', 'registry.py'))
EXECUTABLES = _registry['EXECUTABLES']


def warm_numba_cache(lib_dir):
    """
    Compile the plant's numba kernels of the copy in ``lib_dir`` into numba's cache.

    Runs ``python -m ceva_ros.core.warmup`` on that copy in a child process (this file imports
    neither numba nor the package), so that the first start after the build compiles nothing.
    Without numba it says so; a failure only warns: the plant then compiles on its first start.
    ``CEVA_ROS_WARMUP=0`` skips it.
    """
    if os.environ.get('CEVA_ROS_WARMUP', '1') == '0':
        print('ceva_ros warm-up: skipped (CEVA_ROS_WARMUP=0)', flush=True)
        return
    if not os.path.isfile(os.path.join(lib_dir, package_name, 'core', 'warmup.py')):
        return  # not installed as plain files (an egg): nothing to warm here
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(p for p in (lib_dir, env.get('PYTHONPATH')) if p)
    try:
        rc = subprocess.run([sys.executable, '-m', 'ceva_ros.core.warmup'], cwd=lib_dir,
                            env=env, timeout=900).returncode
    except (OSError, subprocess.SubprocessError) as exc:
        rc = exc
    if rc != 0:
        print(f'warning: ceva_ros warm-up failed ({rc}): the plant kernels compile on the '
              'first start instead', file=sys.stderr, flush=True)


class InstallWarm(install):
    """``setup.py install`` (what ``colcon build`` runs), then the warm-up of the copy."""

    def run(self):
        """Install; then warm numba's cache for the installed copy, unless staged (--root)."""
        super().run()
        if not self.root:  # a staged install (a wheel, a distribution package) runs elsewhere
            self.announce('warming the numba cache of the plant kernels', level=2)
            warm_numba_cache(self.install_lib)


class DevelopWarm(develop):
    """``setup.py develop`` (``colcon build --symlink-install``), then the warm-up in place."""

    def run(self):
        """Link the source tree; then warm numba's cache for the tree it imports from."""
        super().run()
        if not self.uninstall:
            warm_numba_cache(os.path.dirname(os.path.abspath(__file__)))


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'benchmarks']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (os.path.join('share', package_name, 'config'),
         glob('config/*.yaml') + glob('config/*.json') + glob('config/*.xml')),
    ],
    install_requires=['setuptools', 'numpy', 'PyYAML', 'rosbags'],
    zip_safe=True,
    maintainer='ceva_ros developers',
    maintainer_email='ceva-ros@example.com',
    description='Emulated camless engine valve actuator (CEVA) test bench for ROS 2 Jazzy.',
    license='Apache-2.0',
    extras_require={'test': ['pytest', 'scipy', 'mcap', 'mcap-ros2-support'],
                    'fast': ['numba']},
    cmdclass={'install': InstallWarm, 'develop': DevelopWarm},
    entry_points={
        'console_scripts': [f'{name} = {target}' for name, target in EXECUTABLES.items()],
    },
)
