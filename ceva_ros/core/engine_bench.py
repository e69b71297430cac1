"""
The offline engine: every valve of a :mod:`ceva_ros.core.engine` engine on the bench's steps.

Each valve is the offline bench of :mod:`ceva_ros.core.bench` (its plant emulator, detectors,
identifier and controller steps, the same per-sample code the nodes run) with its spread and
its rail temperature, and the engine's timing generator (:class:`ceva_ros.core.engine.ValveEcu`)
in the ECU's place. The valves share the engine's sample clock; nothing couples them but the
engine's run-time changes (a cylinder deactivated or fired again, a valve type's or a valve's
timing), which are applied between samples at their times, so the loop runs every valve up to
the next change and then applies it (what a sample-interleaved loop gives, in fewer calls).

Results per valve: the bench's per-cycle rows (:func:`ceva_ros.core.evaluation.evaluate_cycles`)
of the pulses the ECU commanded in the run's ``cycles`` engine cycles, with the times of the
desired and actual events (``desired_opening_s``, ``opening_s``, ``desired_closing_s``,
``closing_s``: seconds from the run's start, plant truth) and the pulse's hydraulic energy
(``supplied_volume_m3``: the oil the supply delivered from the pulse's issued opening to the
next one, eq 4's ``q_s1 + q_s2`` integrated in the plant; ``energy_j`` = the valve's supply
pressure times it). The engine summary gives the worst settled errors over the valves, the
hydraulic energy of every engine cycle (what every valve's supply delivered within the cycle's
720 degrees, the leakage of a seated or deactivated valve included) and the hydraulic power
``energy per engine cycle / (120 / rpm)``.
"""

from dataclasses import replace
import math
import re
from typing import Any, Dict, List, Mapping, NamedTuple, Optional, Sequence

from ceva_ros.core.bench import Bench, reference_for
from ceva_ros.core.ecu import EcuConfig
from ceva_ros.core.engine import (check_timing, default_firing_order, engine_valves, EngineConfig,
                                  EngineError, EngineLayout, KINDS, valve_ecu_config, ValveEcu,
                                  ValveSpec)
from ceva_ros.core.evaluation import summarize
from ceva_ros.core.faults import Fault
from ceva_ros.core.plant import PlantParams
from ceva_ros.core.scenario import Scenario
from ceva_ros.core.steps import EcuTimingGeneratorStep
import numpy as np


class EngineChange(NamedTuple):
    """
    A run-time change of the engine at ``time_s``.

    ``kind``: ``'deactivate'`` / ``'activate'`` (``target`` a cylinder number) or ``'timing'``
    (``target`` a valve type ``intake`` / ``exhaust`` or a valve name, ``value`` the
    ``(open_deg, close_deg)``).
    """

    time_s: float
    kind: str
    target: Any
    value: Any = None


_CHANGE = re.compile(r'^\s*([^=@\s]+)\s*(?:=\s*([^@]+?))?\s*@\s*([^@\s]+)\s*$')


def parse_change(kind: str, text: str) -> EngineChange:
    """
    Parse a command-line change: ``CYL@T`` (de/activate) or ``TARGET=OPEN:CLOSE@T`` (timing).

    Raises :class:`ceva_ros.core.engine.EngineError` naming what is wrong.
    """
    m = _CHANGE.match(text)
    if m is None:
        form = 'TARGET=OPEN:CLOSE@SECONDS' if kind == 'timing' else 'CYLINDER@SECONDS'
        raise EngineError(f'--{kind} {text!r}: give {form}')
    target, value, when = m.groups()
    try:
        t = float(when)
    except ValueError:
        raise EngineError(f'--{kind} {text!r}: {when!r} is not a time in seconds') from None
    if not (math.isfinite(t) and t >= 0.0):
        raise EngineError(f'--{kind} {text!r}: time {t!r} out of range [0, inf) s')
    if kind == 'timing':
        parts = (value or '').split(':')
        if len(parts) != 2:
            raise EngineError(f'--timing {text!r}: give OPEN:CLOSE crank degrees')
        try:
            angles = (float(parts[0]), float(parts[1]))
        except ValueError:
            raise EngineError(f'--timing {text!r}: OPEN:CLOSE must be numbers') from None
        return EngineChange(t, 'timing', target, angles)
    if value is not None:
        raise EngineError(f'--{kind} {text!r}: give CYLINDER@SECONDS')
    try:
        cyl = int(target)
    except ValueError:
        raise EngineError(f'--{kind} {text!r}: {target!r} is not a cylinder number') from None
    return EngineChange(t, kind, cyl)


class ValveEcuStep(EcuTimingGeneratorStep):
    """The ECU block's step for one engine valve: a :class:`ceva_ros.core.engine.ValveEcu`."""

    def __init__(self, values, period, valve: ValveSpec):
        """Build the valve's timing generator (``valve``: its phase and timing)."""
        self.valve = valve
        super().__init__(values, period)

    def build(self) -> None:
        """Build the valve's :class:`ceva_ros.core.engine.ValveEcu`."""
        v = self.valve
        self.set_core(ValveEcu(valve_ecu_config(self.values, self.period), v.phase_deg,
                               v.open_deg, v.close_deg))
        self.rpm = float(self.core.config.rpm)
        self.reference = None


def _nominal_plant(scenario: Scenario) -> Dict[str, float]:
    base = PlantParams.profile('effective')
    out = {}
    for name in ('friction_b40_n_s_per_m', 'spring_preload_n', 'supply_pressure_pa'):
        out[name] = float(scenario.plant.get(name, getattr(base, name)))
    return out


class EngineBench:
    """
    Every valve of an engine, offline (see the module docstring).

    ``scenario``: the run (oil temperature or cold-start ramp of cylinder 1, rpm, engine
    cycles, controller, block overrides shared by every valve); ``layout`` an
    :class:`ceva_ros.core.engine.EngineLayout` (or its spec text, ``'4x4'``); ``config`` an
    :class:`ceva_ros.core.engine.EngineConfig`; ``changes`` the run-time
    :class:`EngineChange` list (checked before anything runs: a refused one raises
    :class:`ceva_ros.core.engine.EngineError`); ``faults`` valve name -> the
    :class:`ceva_ros.core.faults.Fault` s injected into that valve's bench only (every valve
    then runs its monitors; the report lists what they raised, naming the valve).
    """

    def __init__(self, scenario: Scenario, layout, config: Optional[EngineConfig] = None,
                 changes: Sequence[EngineChange] = (),
                 faults: Optional[Mapping[str, Sequence[Fault]]] = None):
        if isinstance(layout, str):
            layout = EngineLayout.parse(layout)
        self.layout = layout
        self.config = config or EngineConfig()
        self.scenario = scenario
        self.Ts = scenario.sample_time_s
        self.valves = engine_valves(layout, self.config)
        self.reference = reference_for(scenario)  # (the nominal valve's: the desired events)
        nominal = _nominal_plant(scenario)
        self.benches: Dict[str, Bench] = {}
        faults = dict(faults or {})
        unknown = sorted(set(faults) - {v.name for v in self.valves})
        if unknown:
            raise EngineError(f'faults on {unknown[0]}: not a valve of the engine '
                              f'({self.valves[0].name} .. {self.valves[-1].name})')
        #: with faults on some valve, every valve runs its monitors (those of the others must
        #: stay silent)
        self.monitored = bool(faults)
        for v in self.valves:
            sc = replace(scenario, oil_temp_c=scenario.oil_temp_c + v.oil_offset_c,
                         ramp_to_c=None if scenario.ramp_to_c is None
                         else scenario.ramp_to_c + v.oil_offset_c)

            def ecu(values, period, v=v):
                return ValveEcuStep(values, period, v)
            self.benches[v.name] = Bench(
                sc, reference=self.reference, steps={'ecu_timing_generator': ecu},
                params={'plant_emulator': v.plant_values(nominal)},
                faults=list(faults.get(v.name, ())) if self.monitored else None)
        self.supply_pa = {v.name: nominal['supply_pressure_pa'] * v.scale.get(
            'supply_pressure_pa', 1.0) for v in self.valves}
        self.changes = sorted(changes, key=lambda c: c.time_s)
        for c in self.changes:
            self._targets(c)  # (refused before anything runs)
        self.applied: List[Dict[str, Any]] = []
        self.k = 0

    # -- the engine's timing generator -------------------------------------------------------
    def ecu(self, name: str) -> ValveEcu:
        """Return valve ``name``'s timing generator."""
        return self.benches[name].ecu

    @property
    def ecu_config(self) -> EcuConfig:
        """Return the ECU configuration the valves share (rpm, reference times, L, start)."""
        return self.ecu(self.valves[0].name).config

    def _targets(self, change: EngineChange) -> List[str]:
        names = [v.name for v in self.valves]
        if change.kind in ('deactivate', 'activate'):
            cyl = change.target
            if not (isinstance(cyl, int) and 1 <= cyl <= self.layout.cylinders):
                raise EngineError(f'{change.kind} cylinder {cyl!r}: the engine has cylinders '
                                  f'1..{self.layout.cylinders}')
            return [v.name for v in self.valves if v.cylinder == cyl]
        if change.kind == 'timing':
            check_timing(*change.value, what=f'timing {change.target}')
            if change.target in KINDS:
                return [v.name for v in self.valves if v.kind == change.target]
            if change.target in names:
                return [change.target]
            raise EngineError(f'timing {change.target!r}: not a valve type ({", ".join(KINDS)}) '
                              f'nor a valve of the engine ({names[0]} .. {names[-1]})')
        raise EngineError(f'change {change.kind!r}: one of deactivate, activate, timing')

    def apply(self, change: EngineChange,
              among: Optional[Sequence[str]] = None) -> Dict[str, int]:
        """
        Apply ``change`` now (between samples); return valve -> the first cycle it changes.

        ``among``: only the valves of these names (default: all). All or nothing: a timing
        refused for one valve (:class:`EngineError`) changes none.
        """
        targets = self._targets(change)
        if among is not None:
            targets = [n for n in targets if n in among]
        firsts = {}
        if change.kind == 'timing':
            saved = {n: (list(self.ecu(n)._timings), self.ecu(n).timing,
                         self.ecu(n)._next_start) for n in targets}
            try:
                for n in targets:
                    try:
                        firsts[n] = self.ecu(n).set_timing(*change.value)
                    except EngineError as exc:
                        raise EngineError(f'{n}: {exc}') from None
            except EngineError:
                for n, (timings, timing, nxt) in saved.items():
                    ecu = self.ecu(n)
                    ecu._timings, ecu.timing, ecu._next_start = timings, timing, nxt
                raise
        else:
            for n in targets:
                firsts[n] = self.ecu(n).set_active(change.kind == 'activate')
        self.applied.append({'time_s': change.time_s, 'kind': change.kind,
                             'target': change.target, 'value': change.value,
                             'first_cycles': firsts})
        return firsts

    # -- running -------------------------------------------------------------------------------
    @property
    def cycle_samples(self) -> int:
        """Return the samples of one engine cycle (720 deg)."""
        return int(round(120.0 / self.scenario.rpm / self.Ts))

    def window_end_s(self) -> float:
        """Return the end of the run's engine cycles (pulses opened before it are counted)."""
        cfg = self.ecu_config
        return cfg.start_offset_s + self.scenario.cycles * 120.0 / self.scenario.rpm

    def total_samples(self) -> int:
        """Return the samples that cover the cycles and each valve's last pulse and landing."""
        late = max(self.ecu(v.name)._edges(0)[1] for v in self.valves) * self.Ts
        late -= self.ecu_config.start_offset_s
        for c in self.changes:
            if c.kind == 'timing':
                late = max(late, (720.0 + c.value[1]) / 720.0 * 120.0 / self.scenario.rpm)
        extra = int(math.ceil(late / (120.0 / self.scenario.rpm)))
        return int(round(self.ecu_config.start_offset_s / self.Ts)) + \
            (self.scenario.cycles + extra) * self.cycle_samples + 5

    def run(self, progress=None, workers: int = 1) -> 'EngineBench':
        """
        Run every valve to the end, applying the changes at their samples.

        ``progress(done, total)``: valve samples run so far. ``workers`` > 1 runs the valves
        on that many forked processes, each a contiguous share of them (the valves are
        independent between the run-time changes, which every process applies to its own):
        the results are the same, bit for bit, as one process gives. After such a run the
        results live in :meth:`report` and :meth:`valve_cycles` only; the valves' benches
        (:attr:`benches`) stay as built.
        """
        if int(workers) < 1:
            raise ValueError(f'parameter workers={workers!r} out of range: allowed [1, inf)')
        names = [v.name for v in self.valves]
        workers = min(int(workers), len(names))
        if workers > 1:
            return self._run_forked(names, progress, workers)
        self._run_valves(names, progress)
        return self

    def _stops(self) -> List[tuple]:
        n = self.total_samples()
        stops = [(int(math.ceil(c.time_s / self.Ts - 1e-9)), c) for c in self.changes]
        stops.append((n, None))
        return [(min(k, n), c) for k, c in stops]

    def _run_valves(self, names: Sequence[str], progress=None) -> None:
        """Run the valves ``names`` to the end (the changes applied to those of them)."""
        benches = [self.benches[name] for name in names]
        total = self.total_samples() * len(benches)
        done = 0
        for k_stop, change in self._stops():
            if k_stop > self.k:
                for i, bench in enumerate(benches):
                    bench._advance(k_stop - self.k)
                    if progress is not None:
                        progress(done + (i + 1) * (k_stop - self.k), total)
                done += (k_stop - self.k) * len(benches)
                self.k = k_stop
            if change is not None:
                self.apply(change, names)

    def _run_forked(self, names: List[str], progress, workers: int) -> 'EngineBench':
        import multiprocessing
        global _FORKED
        share = [names[i * len(names) // workers:(i + 1) * len(names) // workers]
                 for i in range(workers)]
        ctx = multiprocessing.get_context('fork')
        done = ctx.Array('q', workers, lock=False)  # (valve samples run, one slot per share)
        total = self.total_samples() * len(names)
        _FORKED = (self, done)
        try:
            with ctx.Pool(workers) as pool:
                pending = pool.map_async(_forked_share, enumerate(share), chunksize=1)
                while not pending.ready():
                    pending.wait(0.5)
                    if progress is not None:
                        progress(min(sum(done), total), total)
                parts = pending.get()
        finally:
            _FORKED = None
        for part in parts:
            if isinstance(part, EngineError):  # (a change refused at its time)
                raise part
        self._results = {}
        for part in parts:
            self._results.update(part['valves'])
        self.applied = []
        for i, entry in enumerate(parts[0]['applied']):
            firsts = {}
            for part in parts:
                firsts.update(part['applied'][i]['first_cycles'])
            self.applied.append(dict(entry, first_cycles=firsts))
        self.k = self.total_samples()
        if progress is not None:
            progress(total, total)
        return self

    # -- results -------------------------------------------------------------------------------
    def _supplied(self, name: str):
        """
        Return valve ``name``'s supplied oil summed over its samples, its first sample and count.

        ``(cum, k0, n)``: ``cum[i]`` is the volume the supply gave in the first ``i`` samples
        (sample ``k`` holds what it gave over ``[k - 1, k] Ts``).
        """
        rows = self.benches[name]._rows
        vols = np.fromiter((r[1].supplied_volume_m3 for r in rows), float, len(rows))
        return np.concatenate(([0.0], np.cumsum(vols))), (rows[0][0] if rows else 0), len(rows)

    def _valve_result(self, name: str) -> Dict[str, Any]:
        """Return valve ``name``'s results: its cycles, energy per engine cycle, monitors."""
        got = getattr(self, '_results', None)
        if got is not None:
            return got[name]
        bench = self.benches[name]
        return {'cycles': self._cycles_of(name),
                'energy': self._cycle_energy(name, self.ecu_config.start_offset_s,
                                             120.0 / self.scenario.rpm, self.scenario.cycles),
                'monitor_events': bench.monitor_events(),
                'faults': [f.to_entry() for f in bench.faults or ()]}

    def valve_cycles(self, name: str) -> List[Dict[str, Any]]:
        """Return valve ``name``'s per-cycle rows (see the module docstring)."""
        return self._valve_result(name)['cycles']

    def _cycles_of(self, name: str) -> List[Dict[str, Any]]:
        rows = self.benches[name].cycles()
        cum, k0, n = self._supplied(name)
        ts = self.Ts
        end = self.window_end_s()
        out = []
        opens = [int(round(r['command_open_s'] / ts)) for r in rows]
        for i, r in enumerate(rows):
            # (the pulses the ECU commanded in the run's cycles: desired edge before the end)
            if r['desired_open_event_s'] - self.reference.opening_time_s >= end - 1e-9:
                break
            a = opens[i] + 1 - k0  # the plant integrates the command of k over [k, k + 1]
            b = (opens[i + 1] + 1 - k0) if i + 1 < len(rows) else n
            vol = float(cum[min(b, n)] - cum[min(a, n)])
            r = dict(r, desired_opening_s=r['desired_open_event_s'],
                     opening_s=r['opening_event_s'],
                     desired_closing_s=r['desired_close_event_s'],
                     closing_s=r['closing_event_s'], supplied_volume_m3=vol,
                     energy_j=vol * self.supply_pa[name])
            out.append(r)
        return out

    def _cycle_energy(self, name: str, start: float, cycle_s: float, n: int) -> np.ndarray:
        """Return valve ``name``'s hydraulic energy in each of the first ``n`` engine cycles."""
        cum, k0, count = self._supplied(name)
        # sample k holds what the supply gave over [k - 1, k] Ts: cycle c is (k_c, k_c+1]
        ks = [int(round((start + c * cycle_s) / self.Ts)) for c in range(n + 1)]
        idx = np.clip(np.array(ks) + 1 - k0, 0, count)
        return np.diff(cum[idx]) * self.supply_pa[name]

    def report(self, settle: int = 0) -> Dict[str, Any]:
        """
        Return ``{'engine', 'valves'}``: the engine and its summary, per valve its cycles.

        ``settle``: engine cycles left out of the summaries (each valve's first ``settle``
        pulses).
        """
        valves = {}
        worst = {'opening_error_ms_max': 0.0, 'closing_error_ms_max': 0.0}
        energy = np.zeros(self.scenario.cycles)
        cycle_s = 120.0 / self.scenario.rpm
        missing = 0
        monitor_events: List[Dict[str, Any]] = []
        for v in self.valves:
            result = self._valve_result(v.name)
            rows = result['cycles']
            summary = summarize(rows, settle)
            for key in worst:
                x = summary.get(key, math.nan)
                if not math.isnan(x):
                    worst[key] = max(worst[key], x)
            missing += summary.get('opening_events_missing', 0) + summary.get(
                'closing_events_missing', 0)
            energy += result['energy']
            events = [dict(e, valve=v.name) for e in result['monitor_events']]
            monitor_events.extend(events)
            valves[v.name] = {
                'cylinder': v.cylinder, 'kind': v.kind, 'phase_deg': v.phase_deg,
                'open_deg': v.open_deg, 'close_deg': v.close_deg,
                'spread': dict(v.scale), 'oil_offset_c': v.oil_offset_c,
                'supply_pressure_pa': self.supply_pa[v.name],
                'cycles': rows, 'summary': summary}
            if self.monitored:
                valves[v.name]['faults'] = result['faults']
                valves[v.name]['monitor_events'] = events
        settled = energy[settle:] if len(energy) > settle else energy
        per_cycle = float(np.mean(settled)) if len(settled) else math.nan
        order = self.config.firing_order or None
        engine = {
            'spec': self.layout.spec, 'valves': len(self.valves),
            'firing_order': list(order or default_firing_order(self.layout.cylinders)),
            'rpm': self.scenario.rpm, 'cycles': self.scenario.cycles, 'settled_from': settle,
            'seed': self.config.seed, 'rail_gradient_c': self.config.rail_gradient_c,
            'changes': self.applied,
            'summary': {
                'opening_error_ms_max': worst['opening_error_ms_max'],
                'closing_error_ms_max': worst['closing_error_ms_max'],
                'events_missing': missing,
                'energy_per_engine_cycle_j': per_cycle,
                'hydraulic_power_w': per_cycle / cycle_s,
                'energy_per_engine_cycle_j_by_cycle': [float(e) for e in energy],
            },
        }
        if self.monitored:  # (what the monitors raised, naming the valve, in time order)
            engine['monitor_events'] = sorted(monitor_events, key=lambda e: (e['k'], e['valve']))
            engine['valves_with_monitor_events'] = sorted({e['valve'] for e in monitor_events
                                                           if e['event'] == 'raised'})
        return {'scenario': self.scenario.to_dict(), 'engine': engine, 'valves': valves}


#: the engine a forked worker runs its share of, and the shared count of valve samples run
_FORKED = None


def _forked_share(share):
    """Run share ``(i, names)`` of the engine this process was forked with; return results."""
    i, names = share
    engine, done = _FORKED

    def progress(n, total):
        done[i] = n  # (the share's own slot: one writer, and the parent reads)
    try:
        engine._run_valves(names, progress)
    except EngineError as exc:
        return exc
    return {'valves': {n: engine._valve_result(n) for n in names},
            'applied': engine.applied}
