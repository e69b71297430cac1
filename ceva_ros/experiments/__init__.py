"""
The paper's experiments on the offline bench: numbers (JSON) and plots (PNG).

Every experiment is planned as independent tasks (bench runs, strokes) and a finishing step
(:class:`ceva_ros.experiments.common.Plan`, registered in :data:`PLANS`);
:func:`run_experiments` runs the tasks of one or several experiments spread over the cores
(``multiprocessing``; the results are the same, in the same order, with one worker or many),
then finishes each experiment (in the pool too) and writes ``DIR/NAME.json`` and
``DIR/NAME.png``. ``fast`` shortens the runs (for tests); the defaults are the settings of
docs/results.md. ``progress(text)`` receives lines of progress.

* ``fig3``: lift and velocity near the seat with and without the snubber at 40 degC
  (section 2.1, Figure 3), plant stepped at a fine period.
* ``snubber``: the closing snubber's orifice law swept against section 2.1's 0.3 m/s through
  the last mm and Table 1's 5 ms closing time.
* ``fig7``: the simplified linear model (eqs 1, 5) against the nonlinear model (eqs 1-4) over an
  engine cycle at -3, 20 and 40 degC, Table 1 read literally and the identifier's nominal model.
* ``fig9``: identified damping ``b_hat`` (eqs 6-12) and peak velocities at -3, 20, 40 degC.
* ``fig13`` / ``fig14``: lift and velocity over one engine cycle at -3 and 40 degC, open loop /
  with the paper's timing controller (eqs 13-15, Table 2), desired events marked (section 4.2).
* ``timing-sweep``: event timing errors for oil temperatures x engine speeds x controllers.
* ``cold-start``: a cold start (oil warming from -3 to 40 degC), per-cycle errors, K and b_hat.
* ``faults``: every fault of :mod:`ceva_ros.core.faults` against every controller: detected or
  not and after how many engine cycles, event errors, landing velocity, the valve off its seat
  outside its schedule (docs/faults.md).
* ``engine``: a 4x4 engine's cold start under the paper's controllers and the improved one
  (valve x cycle heat maps of the timing error), its lift diagram over crank angle, its
  hydraulic energy against oil temperature and rpm, a cylinder deactivation step
  (docs/engine.md).
"""

import json
import os
import time
from typing import Any, Callable, Dict, Iterable, Optional

from ceva_ros.experiments.common import clean, DPI, Plan, stderr_progress, Task
from ceva_ros.experiments.engine import engine_table, plan_engine
from ceva_ros.experiments.faults import faults_table, plan_faults
from ceva_ros.experiments.identification import FIG9_TEMPS_C, PAPER_B_HAT, plan_fig9
from ceva_ros.experiments.models import plan_fig7
from ceva_ros.experiments.parallel import default_workers, run_tasks
from ceva_ros.experiments.snubber import plan_fig3, plan_snubber
from ceva_ros.experiments.timing import (
    IMPROVED_TOL_MS, LITERAL_CONTROL, plan_cold_start, plan_fig13, plan_fig14,
    plan_timing_sweep, SWEEP_CONTROLLERS, SWEEP_RPMS, sweep_table, SWEEP_TEMPS_C)

__all__ = ['engine_table', 'EXPERIMENTS', 'faults_table', 'FIG9_TEMPS_C', 'IMPROVED_TOL_MS',
           'LITERAL_CONTROL',
           'PAPER_B_HAT', 'PLANS', 'SWEEP_CONTROLLERS', 'SWEEP_RPMS', 'SWEEP_TEMPS_C',
           'default_workers', 'run_experiment', 'run_experiments', 'stderr_progress',
           'sweep_table']

#: name -> plan(fast=False, **options) -> Plan
PLANS: Dict[str, Callable[..., Plan]] = {
    'fig3': plan_fig3, 'snubber': plan_snubber, 'fig7': plan_fig7, 'fig9': plan_fig9,
    'fig13': plan_fig13, 'fig14': plan_fig14, 'timing-sweep': plan_timing_sweep,
    'cold-start': plan_cold_start, 'faults': plan_faults, 'engine': plan_engine,
}


def _serial(name: str) -> Callable:
    def run(fast: bool = False, progress=None, **options):
        plan = PLANS[name](fast=fast, **options)
        results = run_tasks(plan.tasks, workers=1, done=_Progress({name: plan}, progress).done)
        return plan.finish(results, **plan.finish_kwargs)
    run.__name__ = name.replace('-', '_')
    run.__doc__ = PLANS[name].__doc__
    return run


#: name -> fn(fast=False, progress=None, **options) -> (data, figure), in this process.
EXPERIMENTS: Dict[str, Callable] = {name: _serial(name) for name in PLANS}


class _Progress:
    """Progress lines: per experiment, completed tasks out of all, at most every 2 s."""

    def __init__(self, plans: Dict[str, Plan], progress, every_s: float = 2.0):
        self.progress = progress
        self.owner = [name for name, plan in plans.items() for _ in plan.tasks]
        self.total = {name: len(plan.tasks) for name, plan in plans.items()}
        self.unit = {name: plan.unit for name, plan in plans.items()}
        self.count = dict.fromkeys(plans, 0)
        self.t0 = time.perf_counter()
        self.last = dict.fromkeys(plans, -1e9)
        self.every_s = every_s

    def done(self, i: int, _seconds: float) -> None:
        if self.progress is None:
            return
        name = self.owner[i]
        self.count[name] += 1
        now = time.perf_counter()
        finished = self.count[name] == self.total[name]
        if finished or now - self.last[name] >= self.every_s:
            self.last[name] = now
            self.progress(f'{name}: {self.count[name]}/{self.total[name]} {self.unit[name]} '
                          f'({now - self.t0:.1f} s)')


def _finish_and_write(name: str, plan_finish, finish_kwargs, results, out_dir: str,
                      fast: bool) -> Dict[str, Any]:
    data, fig = plan_finish(results, **finish_kwargs)
    data = clean({'experiment': name, 'fast': fast} | data)
    fig.savefig(os.path.join(out_dir, f'{name}.png'), dpi=DPI)
    with open(os.path.join(out_dir, f'{name}.json'), 'w') as f:
        json.dump(data, f, indent=1, allow_nan=False)
    return data


def _warm_up() -> None:
    """Compile (or load) the nonlinear plant's kernel in this process."""
    from ceva_ros.core.plant import CevaPlant
    CevaPlant().update(0.0, 1e-3, 12.0)


def run_experiments(names: Iterable[str], out_dir: str, fast: bool = False,
                    progress: Optional[Callable[[str], None]] = None,
                    workers: Optional[int] = None,
                    options: Optional[Dict[str, Dict[str, Any]]] = None) -> Dict[str, Any]:
    """
    Run experiments ``names`` and write ``out_dir/NAME.json`` and ``.png`` for each.

    The tasks of all of them share one pool of ``workers`` processes (None = every core,
    1 = in this process); ``options[name]`` are an experiment's keyword options. Returns the
    data of each experiment by name (what its JSON holds).
    """
    names = list(names)
    for name in names:
        if name not in PLANS:
            raise ValueError(f'parameter experiment={name!r} not allowed: one of '
                             f'{", ".join(PLANS)}')
    options = options or {}
    os.makedirs(out_dir, exist_ok=True)
    plans = {name: PLANS[name](fast=fast, **options.get(name, {})) for name in names}
    tasks = [task for plan in plans.values() for task in plan.tasks]
    if (workers is None or workers > 1) and len(tasks) > 1:
        _warm_up()  # forked workers inherit the compiled plant kernel instead of each loading it
    results = run_tasks(tasks, workers, _Progress(plans, progress).done)
    finishing, i = [], 0
    for name, plan in plans.items():
        n = len(plan.tasks)
        finishing.append(Task(_finish_and_write, (name, plan.finish, plan.finish_kwargs,
                                                  results[i:i + n], out_dir, fast),
                              cost=float(n)))
        i += n
    done = run_tasks(finishing, workers)
    return dict(zip(plans, done))


def run_experiment(name: str, out_dir: str, fast: bool = False,
                   progress: Optional[Callable[[str], None]] = None,
                   workers: Optional[int] = None, **options) -> Dict[str, Any]:
    """Run experiment ``name``, write ``out_dir/name.json`` and ``.png``; return the data."""
    return run_experiments([name], out_dir, fast, progress, workers, {name: options})[name]
