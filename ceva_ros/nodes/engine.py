"""
Engine nodes: a whole camless engine in the node graph, one message per signal for all valves.

An engine of C cylinders x V valves (docs/engine.md) runs as two nodes, the paper's two sides
(:mod:`ceva_ros.core.engine_sides`):

* ``engine_hardware``: every valve's plant emulator (with its spread, its rail temperature and
  its laser) and its open and close detectors. Input ``engine/servo/command``; outputs
  ``engine/laser/lift``, ``engine/open_detector/state``, ``engine/close_detector/state``.
* ``engine_controller``: every valve's damping identifier and timing controller, and the
  engine's timing generator (firing order, timing per valve type, deactivation). Inputs: the
  hardware's three signals; output ``engine/servo/command``.

Each signal is one ``sensor_msgs/JointState`` per sample with one joint per valve (named as
the valve, ``cyl2_intake1``), so the DDS cost of a sample does not grow with the valves.
``ros2 run ceva_ros engine_hardware`` and ``engine_controller`` run them as two processes (the
``bench`` layout), ``ros2 run ceva_ros engine`` both in one (``one``); either way on the
process group's sample clock, in real time or lockstep (``-p lockstep:=true``), with the
bench's stamping, input checks, hold policy (a late sample: the newest one held), safe
states (a lost ``engine/servo/command``: every servo valve de-energised, every valve seated)
and /diagnostics. Both sides must be given the same engine parameters (``engine``,
``engine_config``, ``oil_temp_c``, ``rpm``, ...): each builds the same engine from them.

``record_dir``: each node writes what its blocks gave at every sample, per valve, to
``<record_dir>/<node name>.rows.pickle`` when its group has run its ``samples`` (or when the
process stops); ``ceva-bench run --engine`` makes the engine's report from these two files
(:func:`ceva_ros.core.engine_sides.merge_rows`).
"""

import gc
import math
import os
import pickle
import sys
from typing import Any, Dict, List

from ceva_ros.core.controller import MODES
from ceva_ros.core.engine_sides import SIDES
from ceva_ros.core.paramspec import ParamSpec
from ceva_ros.core.steps import LOST
from ceva_ros.ros import topics
from ceva_ros.ros.base_node import CevaNode, JointOutput
from ceva_ros.ros.runner import run_node
from ceva_ros.ros.signals import CANONICAL, engine_detector_arrays

#: The parameters of an engine node (both sides take the same values).
ENGINE_SPECS = (
    ParamSpec('engine', '1x1', '1', 'the engine: C cylinders x V valves (1x1 .. 16x8)',
              read_only=True),
    ParamSpec('engine_config', '', '1', 'the engine file (firing order, timing per valve '
              'type, spread, rail gradient); empty: config/engine.yaml', read_only=True),
    ParamSpec('oil_temp_c', 40.0, 'degC', "oil temperature at cylinder 1's valves (the rail "
              'warms along the engine)', low=-40.0, high=150.0, read_only=True),
    ParamSpec('oil_ramp_to_c', 0.0, 'degC', 'a cold start: the oil warms linearly to this '
              'over oil_ramp_s (oil_ramp_s 0: no ramp)', low=-40.0, high=150.0,
              read_only=True),
    ParamSpec('oil_ramp_s', 0.0, 's', 'duration of the cold-start ramp (0: none)', low=0.0,
              high=1e6, read_only=True),
    ParamSpec('rpm', 1000.0, 'rev/min', 'engine speed', low=1.0, high=20000.0,
              read_only=True),
    ParamSpec('cycles', 20, '1', 'engine cycles of the run (its report and its last pulses)',
              low=1, high=10 ** 9, read_only=True),
    ParamSpec('controller', 'improved', '1', "every valve's timing controller (Table 2)",
              choices=tuple(MODES), read_only=True),
    ParamSpec('changes', '', '1', "the engine's run-time changes, ';'-separated: "
              "'deactivate CYL@S', 'activate CYL@S', 'timing TARGET=OPEN:CLOSE@S' "
              '(docs/engine.md)', read_only=True),
    ParamSpec('change', '', '1', 'engine_controller, at run time: a change of the engine from '
              "the next sample on: 'deactivate CYL', 'activate CYL' or 'timing "
              "TARGET=OPEN:CLOSE' (docs/engine.md); one that cannot be is refused and changes "
              'nothing'),
    ParamSpec('floor', False, '1', "a benchmark's floor: take and publish the same messages "
              'at every sample without running the blocks (benchmarks/engine_graph.py)',
              read_only=True),
    ParamSpec('record_dir', '', '1', 'a directory the node writes its per-valve records to '
              '(<node name>.rows.pickle); empty: none', read_only=True),
)

#: A node with a ``record_dir`` says how far it got there every this many samples.
PROGRESS_SAMPLES = 500

#: The records of every valve (about a hundred tuples a sample for 16 valves) live for the
#: run: every this many samples they are moved out of the garbage collector's view
#: (``gc.freeze()``, a list splice), so that no collection scans them again and again. Left to
#: the collector, its collections of them grew to pauses of tens of ms, which skipped
#: thousands of samples of a 60 s real-time run (docs/benchmarks.md).
FREEZE_SAMPLES = 20

#: What the consumers of each crossing wire do while it is lost.
SAFE_STATES = {
    'servo_command': "every valve's servo valve de-energised (0 V), the valves closing",
    'laser_lift': 'every identifier frozen (b_hat held)',
    'open_detector_state': 'every controller without opening measurements (K held)',
    'close_detector_state': 'every controller without closing measurements (K held)',
}


def parse_change_item(item: str):
    """``'deactivate 3@2.0'`` / ``'timing intake=340:600@1'`` -> one change (EngineError)."""
    from ceva_ros.core.engine import EngineError
    from ceva_ros.core.engine_bench import parse_change
    kind, _, rest = item.strip().partition(' ')
    if kind not in ('deactivate', 'activate', 'timing'):
        raise EngineError(f'changes {item!r}: begin with deactivate, activate or timing')
    return parse_change(kind, rest.strip())


def parse_changes(text: str) -> list:
    """``'deactivate 3@2.0; timing intake=340:600@1'`` -> the engine's changes (EngineError)."""
    return [parse_change_item(x) for x in str(text).split(';') if x.strip()]


def build_engine(values: Dict[str, Any], sample_time_s: float = 1e-3):
    """Return the :class:`ceva_ros.core.engine_bench.EngineBench` of an engine node's values."""
    from ceva_ros.core.engine import EngineConfig, EngineLayout
    from ceva_ros.core.engine_bench import EngineBench
    from ceva_ros.core.scenario import Scenario
    ramp = values['oil_ramp_s'] > 0
    sc = Scenario(oil_temp_c=values['oil_temp_c'], rpm=values['rpm'], cycles=values['cycles'],
                  controller=values['controller'], sample_time_s=sample_time_s,
                  ramp_to_c=values['oil_ramp_to_c'] if ramp else None,
                  ramp_s=values['oil_ramp_s'] if ramp else 0.0)
    layout = EngineLayout.parse(values['engine'])
    path = values['engine_config']
    config = EngineConfig.load(path) if path else EngineConfig()
    return EngineBench(sc, layout, config, parse_changes(values['changes']))


class EngineSideNode(CevaNode):
    """One side of an engine's bench, every valve (see the module docstring)."""

    side = None
    _written = False

    def __init__(self, side: str = 'engine_hardware', node_name: str = '', **kwargs):
        if side not in SIDES:
            raise ValueError(f'side={side!r} not allowed: one of {", ".join(SIDES)}')
        super().__init__(node_name or side, node_specs=ENGINE_SPECS, block=side,
                         settable=('change',), **kwargs)
        from ceva_ros.core.engine import EngineError
        from ceva_ros.core.engine_sides import EngineSide
        try:
            self.engine = build_engine(self.params, self.Ts)
        except (EngineError, OSError) as exc:
            raise ValueError(str(exc)) from None
        self.side = EngineSide(self.engine, side)
        self.valves: List[str] = list(self.side.names)
        topics.engine_topics(self.valves)
        for w in self.side.takes:
            key = f'engine_{w}'  # (decoded as its canonical decoder: bus values taken as is)
            self.add_input(key, CANONICAL[key], None, safe_state=SAFE_STATES[w],
                           fault=f'{key}_lost')
        self._takes = tuple((w, self.inputs[f'engine_{w}']) for w in self.side.takes)
        self.outs = {w: JointOutput(self, f'engine_{w}') for w in self.side.gives}
        #: the controller side's status of every valve (K, b_hat, E_timing; for users)
        self.status_out = JointOutput(self, 'engine_controller_status') \
            if 'timing_controller' in self.side.blocks else None
        self._values: Dict[str, Any] = {}
        #: the floor's outputs (each given wire's first sample, published again and again)
        self._floor = self.side.step(0, dict.fromkeys(self.side.takes)) \
            if self.params['floor'] else None
        if self._floor is not None:
            self.side.rows = [[] for _ in self.valves]
        for steps in self.side.steps:  # (the plants' compiled kernels, before sample 0)
            for s in steps:
                core = s.core
                if hasattr(core, 'warm_up'):
                    core.warm_up()
        self.start()

    def on_tick(self, k: int, t: float) -> None:
        """Sample k of every valve: the side's steps on the other side's sample k - 1."""
        values = self._values
        active = self.faults.active
        for w, inp in self._takes:
            if active and (inp.fault in active or inp.mixed_until is not None):
                values[w] = LOST
            else:
                values[w] = None if inp.value_sample is None else inp.value
        got = self._floor
        if got is None:
            got = self.side.step(k - self.k_origin, values)
        for w, vals in got.items():
            out = self.outs[w]
            if w == 'servo_command':
                out.effort[:] = vals
            elif w == 'laser_lift':
                out.position[:] = vals
                if any(map(math.isnan, vals)):
                    vals = None  # (in-process inputs decode the message, as DDS ones do)
            else:
                out.position[:], out.velocity[:], out.effort[:] = engine_detector_arrays(vals)
            out.publish(k, vals)
        status = self.status_out
        if status is not None and self._floor is None:
            n = len(self.valves)
            pos, vel, eff = status.position, status.velocity, status.effort
            for i, rows in enumerate(self.side.rows):
                _, idt, _ecu, ctl = rows[-1]
                pos[i] = float(ctl.k)
                vel[i] = idt.b_hat
                eff[i] = ctl.e_timing_open_s
                eff[n + i] = ctl.e_timing_close_s
            status.publish(k)
        done = k - self.k_origin + 1
        if done % FREEZE_SAMPLES == 0:
            gc.freeze()
        if done % PROGRESS_SAMPLES == 0 and self.params['record_dir']:
            self._progress(done)
        samples = self.params['samples']
        if samples and done >= samples:
            self.write_records()

    def _progress(self, done: int) -> None:
        try:
            with open(os.path.join(self.params['record_dir'],
                                   f'{self.get_name()}.progress'), 'w') as f:
                f.write(str(done))
        except OSError:
            pass

    def check_parameter(self, name: str, value: Any) -> None:
        """``change`` at run time: applied from the next sample on, or refused (ValueError)."""
        super().check_parameter(name, value)
        if name != 'change' or not str(value).strip():
            return
        from ceva_ros.core.engine import EngineError
        if self.side is None or 'ecu_timing_generator' not in self.side.blocks:
            raise ValueError(f'parameter change={value!r}: the engine_controller changes the '
                             'engine (its timing generator), not this node')
        t = 0.0 if self.k is None else (self.k + 1 - self.k_origin) * self.Ts
        try:
            change = parse_change_item(f'{str(value).strip()}@{t!r}')
            self.side.apply_now(change)  # (all or nothing: a refused one changes nothing)
        except EngineError as exc:
            raise ValueError(f'parameter change={value!r} refused: {exc}') from None

    def write_records(self) -> None:
        """Write the per-valve records to ``record_dir`` (once; atomically)."""
        where = self.params['record_dir'] if self.side is not None else ''
        if self._written or not where:
            return
        self._written = True
        path = os.path.join(where, f'{self.get_name()}.rows.pickle')
        doc = {'side': self.block, 'valves': self.valves, 'rows': self.side.rows,
               'applied': self.engine.applied, 'skipped_samples': self.skipped_samples,
               'late_ticks': self.late_ticks, 'ticks': self.ticks,
               'late_samples': {inp.topic.name: inp.late for inp in self.inputs.values()},
               'held_age_max': {inp.topic.name: inp.held_age_max
                                for inp in self.inputs.values()},
               'refused': {inp.topic.name: dict(inp.refused) for inp in self.inputs.values()}}
        tmp = path + '.tmp'
        with open(tmp, 'wb') as f:
            pickle.dump(doc, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)

    def destroy_node(self):
        """Write the records if the run did not reach its end (the process stops), then go."""
        try:
            self.write_records()
        except OSError as exc:
            self.get_logger().error(f'record_dir: {exc}')
        return super().destroy_node()

    def extra_diagnostics(self):
        """Name the engine and count its valves."""
        return [('engine', self.params['engine']), ('valves', str(len(self.valves)))]


def build_engine_group(context, sides=tuple(SIDES), **kwargs):
    """Build the engine nodes ``sides`` as one process group (not started)."""
    from ceva_ros.ros.group import ProcessGroup
    group = ProcessGroup(sides)
    try:
        for side in sides:
            EngineSideNode(side, context=context, group=group, **kwargs)
    except Exception:
        for n in group.nodes:
            n.destroy_node()
        raise
    return group


def _factory(sides):
    def make(context):
        return build_engine_group(context, sides)
    make.node_names = sides
    return make


def main(args=None) -> int:
    """``ros2 run ceva_ros engine``: both sides of the engine in one process."""
    return run_node(_factory(tuple(SIDES)), args, prog='engine')


def main_hardware(args=None) -> int:
    """``ros2 run ceva_ros engine_hardware``: every valve's plant and detectors."""
    return run_node(_factory(('engine_hardware',)), args, prog='engine_hardware')


def main_controller(args=None) -> int:
    """``ros2 run ceva_ros engine_controller``: every valve's identifier, controller, ECU."""
    return run_node(_factory(('engine_controller',)), args, prog='engine_controller')


if __name__ == '__main__':
    which = sys.argv.pop(1) if len(sys.argv) > 1 and not sys.argv[1].startswith('-') else ''
    sys.exit({'': main, 'hardware': main_hardware,
              'controller': main_controller}[which]())
