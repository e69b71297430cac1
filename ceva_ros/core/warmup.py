"""
Warm start: compile the plant's numba kernels into numba's on-disk cache ahead of the first run.

``python -m ceva_ros.core.warmup`` runs the plant emulator block (``core/emulator.py``) through
one whole stroke (open, full lift, close, seat impact, a lost command) in every configuration
the bench steps it in: the nonlinear model at a constant oil temperature (the emulator's short
path) and on a cold-start ramp (the oil-dependent coefficients rebuilt every sample), the
throw-away stroke of :meth:`~ceva_ros.core.emulator.PlantEmulator.warm_up` that the plant
emulator node runs at start-up, and the linear model (eqs 1, 5: numpy only, no kernel). Every
kernel of :mod:`ceva_ros.core.hydraulics` those calls reach compiles once, with the argument
types the bench passes, and numba stores it (``@njit(cache=True)``) where every later process
loads it instead of compiling it again: ``__pycache__`` next to the ``hydraulics.py`` that is
imported, or ``$NUMBA_CACHE_DIR``. On a warm cache nothing compiles: numba loads the kernel
(about half a second, mostly its own first-use set-up, which any plant process pays) and the
strokes take milliseconds.

It prints one line saying what it did; exit status 0, or 1 when a kernel compiled but its cache
entry could not be written. ``make venv`` runs it after installing the package, and so does the
package's ``setup.py install`` / ``setup.py develop`` (what ``colcon build`` runs, plain and
``--symlink-install``) on the copy the nodes import.
"""

import argparse
import glob
import os
import sys
import time
from typing import Any, Dict

#: Samples of one stroke at 1 ms: 40 ms at 12 V (opening, full lift), then 0 V (closing, the
#: seat impact and rest on the seat); one sample with the command lost (the servo's safe state).
STROKE_SAMPLES = 120
STROKE_ON_SAMPLES = 40
STROKE_LOST_SAMPLE = 100
SAMPLE_TIME_S = 1e-3

#: The configurations of the plant emulator the bench and the node graph step.
CONFIGURATIONS = (
    {'model': 'nonlinear', 'oil_temp_c': 40.0},
    {'model': 'nonlinear', 'oil_temp_c': -3.0, 'oil_ramp_to_c': 40.0, 'oil_ramp_s': 0.06},
    {'model': 'linear', 'oil_temp_c': -3.0, 'oil_ramp_to_c': 40.0, 'oil_ramp_s': 0.06},
)


def kernels() -> Dict[str, Any]:
    """Return the numba dispatchers of :mod:`ceva_ros.core.hydraulics` by name (none without)."""
    from ceva_ros.core import hydraulics
    return {name: obj for name, obj in vars(hydraulics).items()
            if hasattr(obj, 'py_func') and hasattr(obj, 'stats')}


def exercise() -> None:
    """Run the plant emulator through one stroke in each of :data:`CONFIGURATIONS`."""
    from ceva_ros.core.emulator import PlantEmulator
    for values in CONFIGURATIONS:
        emulator = PlantEmulator(values)
        emulator.warm_up()
        for k in range(STROKE_SAMPLES):
            command = 12.0 if k < STROKE_ON_SAMPLES else 0.0
            emulator.update(k * SAMPLE_TIME_S, SAMPLE_TIME_S,
                            None if k == STROKE_LOST_SAMPLE else command)


def cache_counts() -> Dict[str, Dict[str, Any]]:
    """
    Return, per kernel used so far in this process, its numba cache hits and misses.

    ``{name: {'hits': n, 'misses': n, 'cache_path': dir}}``: a miss is a signature compiled in
    this process, a hit one loaded from the cache. A kernel called only from another compiled
    kernel is linked into its caller and loads with it (it appears only when it compiled).
    """
    out = {}
    for name, d in sorted(kernels().items()):
        stats = d.stats
        hits, misses = int(sum(stats.cache_hits.values())), int(sum(stats.cache_misses.values()))
        if hits or misses:
            out[name] = {'hits': hits, 'misses': misses, 'cache_path': stats.cache_path}
    return out


def _stored(name: str, cache_path: str) -> bool:
    """Return True when ``cache_path`` holds numba's cache index of kernel ``name``."""
    pattern = os.path.join(glob.escape(cache_path or ''), f'*.{name}-*.nbi')
    return bool(cache_path) and bool(glob.glob(pattern))


def warm_up() -> Dict[str, Any]:
    """
    Compile (or load) every plant kernel the bench uses; return what happened.

    Keys: ``numba`` (False when numba is not installed or its JIT is disabled), ``compiled``
    and ``loaded`` (names of the kernels compiled in this call, and loaded from the cache),
    ``unstored`` (compiled but without a cache entry), ``cache_dirs``, ``seconds`` (the
    strokes, without the imports).
    """
    if not kernels():  # interpreted: nothing to compile, nothing to cache
        return {'numba': False, 'compiled': [], 'loaded': [], 'unstored': [], 'cache_dirs': [],
                'seconds': 0.0}
    t0 = time.perf_counter()
    exercise()
    seconds = time.perf_counter() - t0
    counts = cache_counts()
    compiled = [n for n, c in counts.items() if c['misses']]
    return {'numba': True, 'compiled': compiled,
            'loaded': [n for n, c in counts.items() if c['hits']],
            'unstored': [n for n in compiled if not _stored(n, counts[n]['cache_path'])],
            'cache_dirs': sorted({c['cache_path'] for c in counts.values() if c['cache_path']}),
            'seconds': seconds}


def summary(result: Dict[str, Any]) -> str:
    """Return the one line that says what :func:`warm_up` did."""
    head = 'ceva_ros warm-up:'
    if not result['numba']:
        return (f'{head} numba is not installed (or NUMBA_DISABLE_JIT is set): the plant '
                'kernels run interpreted, nothing to compile')
    where = ', '.join(result['cache_dirs']) or 'no cache directory'
    n, secs = len(result['compiled']), result['seconds']
    if result['unstored']:
        return (f'{head} compiled {n} plant kernel(s) in {secs:.1f} s but numba could not cache '
                f'{", ".join(result["unstored"])} ({where}): every start compiles them again')
    if n:
        loaded = f', {len(result["loaded"])} loaded from it' if result['loaded'] else ''
        return (f'{head} compiled {n} plant kernel(s) into the numba cache {where} in '
                f'{secs:.1f} s{loaded}; the plant now starts without compiling')
    return (f'{head} the numba cache {where} is warm: {len(result["loaded"])} plant kernel(s) '
            f'loaded in {secs:.2f} s, nothing compiled')


def main(argv=None) -> int:
    """Warm numba's cache for the plant kernels; print one line; return the exit status."""
    argparse.ArgumentParser(
        prog='python -m ceva_ros.core.warmup',
        description='Compile the plant kernels of ceva_ros.core.hydraulics into the numba cache '
                    '(__pycache__ next to hydraulics.py, or $NUMBA_CACHE_DIR), so that the '
                    'next start of the plant compiles nothing; a no-op when the cache is warm.'
    ).parse_args(argv)
    result = warm_up()
    print(summary(result), flush=True)
    return 1 if result['unstored'] else 0


if __name__ == '__main__':
    sys.exit(main())
