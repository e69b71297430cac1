"""
What can fail on the bench, declared once: fault types, faults, scenario files, node parameters.

A fault is one of :data:`FAULT_TYPES` (laser, open / close detectors, servo valve, hydraulics,
wires, a crashed block), with its parameters declared by :class:`ParamSpec` s (type, SI unit,
range, description), a target (a block of :data:`ceva_ros.core.wiring.BLOCKS` or a wire key of
:data:`ceva_ros.core.wiring.WIRES`), a start time and a duration (None: to the end of the run):
a :class:`Fault`. :func:`load_faults` reads a scenario file (YAML: a list of entries with
``fault``, ``start_s``, ``duration_s``, optional ``target`` and ``seed``, and the fault's own
parameters); :func:`parameter_specs` / :func:`faults_from_parameters` turn the same specs into
node parameters (``fault.<type>.enabled``, ``fault.<type>.<parameter>``) and back.
:data:`DETECTIONS` says what the monitors (:mod:`ceva_ros.core.monitors`) name for each type.
The models that apply the faults are :mod:`ceva_ros.core.faultmodels`.
"""

from dataclasses import dataclass
import math
import os
from typing import Any, Callable, Dict, Iterable, List, Mapping, Optional, Tuple

from ceva_ros.core.paramspec import ParamSpec, spec_table
from ceva_ros.core.topology import BLOCKS, outputs_of, WIRES

KINDS = ('sensor', 'wire', 'actuator', 'hydraulic', 'crash')
#: Wires that someone consumes (``controller_status`` is for observers only).
CONSUMED_WIRES = tuple(k for k, w in WIRES.items() if w.consumers)
DETECTORS = ('open_detector', 'close_detector')
#: Fields of a scenario-file entry besides the fault's own parameters.
ENTRY_FIELDS = ('fault', 'target', 'start_s', 'duration_s', 'seed')


@dataclass(frozen=True)
class FaultType:
    """
    One kind of failure: name, kind, the model that applies it, its targets and parameters.

    ``model`` is one of ``laser``, ``detector``, ``servo``, ``hydraulics``, ``wire``,
    ``crash``; ``targets`` the blocks or wire keys it may apply to (the first is the default).
    """

    name: str
    kind: str
    model: str
    targets: Tuple[str, ...]
    specs: Dict[str, ParamSpec]
    description: str


def _t(name, kind, model, targets, description, *specs) -> FaultType:
    return FaultType(name, kind, model, tuple(targets), spec_table(specs), description)


_PLANT = ('plant_emulator',)
_RATE = {'low': 0.0, 'high': 1.0, 'low_exclusive': True}

#: Every fault the bench can inject, by name.
FAULT_TYPES: Dict[str, FaultType] = {t.name: t for t in (
    _t('laser_noise', 'sensor', 'laser', _PLANT,
       'Gaussian noise added to the laser lift x_m',
       ParamSpec('std_m', 5e-6, 'm', 'standard deviation of the added noise (10 x the '
                 'OptoNCDT 1700-10 resolution of 0.5 um)', low=0.0, high=1e-3,
                 low_exclusive=True)),
    _t('laser_bias', 'sensor', 'laser', _PLANT, 'constant offset of the laser lift x_m',
       ParamSpec('bias_m', 0.1e-3, 'm', 'offset added to the measured lift', low=-0.01,
                 high=0.01)),
    _t('laser_gain', 'sensor', 'laser', _PLANT, 'gain error of the laser lift x_m (zero at the '
       'seat)', ParamSpec('gain', 0.97, '1', 'measured lift = gain x lift', low=0.0, high=10.0,
                          low_exclusive=True)),
    _t('laser_dropout', 'sensor', 'laser', _PLANT,
       'laser samples lost: NaN, or the previous sample held',
       ParamSpec('mode', 'nan', '1', 'nan: the sample is NaN; hold: the previous one is repeated',
                 choices=('nan', 'hold')),
       ParamSpec('rate', 0.05, '1', 'fraction of the samples lost (1: every sample, a span '
                 'for the duration)', **_RATE)),
    _t('laser_stuck', 'sensor', 'laser', _PLANT, 'the laser output freezes',
       ParamSpec('hold', True, '1', 'freeze at the value of the first faulty sample (else at '
                 'value_m)'),
       ParamSpec('value_m', 0.0, 'm', 'the frozen value when hold is false', low=-0.01,
                 high=0.02)),
    _t('laser_resolution', 'sensor', 'laser', _PLANT, 'coarser quantisation of the laser lift',
       ParamSpec('resolution_m', 0.2e-3, 'm', 'quantisation step of the measured lift',
                 low=0.0, high=0.01, low_exclusive=True)),
    _t('detector_stuck_closed', 'sensor', 'detector', DETECTORS,
       'the contact switch stays closed: the detector reports its contact every sample'),
    _t('detector_stuck_open', 'sensor', 'detector', DETECTORS,
       'the contact switch stays open: the detector never reports its contact'),
    _t('detector_missed', 'sensor', 'detector', DETECTORS,
       'contact make edges missed: the contact stays open until the valve leaves',
       ParamSpec('rate', 0.5, '1', 'fraction of the make edges missed', **_RATE)),
    _t('detector_chatter', 'sensor', 'detector', DETECTORS,
       'contact bounce at every make and break edge',
       ParamSpec('count', 3, '1', 'bounces per edge', low=1.0, high=100.0),
       ParamSpec('bounce_s', 1e-3, 's', 'duration of each open and closed phase of a bounce '
                 '(whole samples, at least one)', low=0.0, high=0.1, low_exclusive=True)),
    _t('detector_delay', 'sensor', 'detector', DETECTORS, 'the contact reported late',
       ParamSpec('samples', 3, '1', 'added delay of the contact (samples)', low=1.0,
                 high=1000.0)),
    _t('servo_delay', 'actuator', 'servo', _PLANT,
       'added pure delay of the servo valve (Figure 6 tau_delay)',
       ParamSpec('samples', 3, '1', 'added delay of the command at the servo valve (samples)',
                 low=1.0, high=1000.0)),
    _t('servo_gain', 'actuator', 'servo', _PLANT, 'reduced servo valve gain',
       ParamSpec('gain', 0.6, '1', 'spool opening = gain x command / 12 V', low=0.0, high=1.0,
                 low_exclusive=True)),
    _t('servo_stuck', 'actuator', 'servo', _PLANT,
       'stuck spool: it stays where it is when the fault starts'),
    _t('supply_drop', 'hydraulic', 'hydraulics', _PLANT,
       'supply pressure P_s drop (eq 4), a step or a ramp',
       ParamSpec('scale', 0.6, '1', 'P_s after the drop / nominal P_s', low=0.0, high=1.0,
                 low_exclusive=True),
       ParamSpec('ramp_s', 0.0, 's', 'duration of the ramp to the dropped pressure (0: a step)',
                 low=0.0, high=1e4)),
    _t('leakage', 'hydraulic', 'hydraulics', _PLANT,
       'leakage coefficient C of eqs (2)-(3) increased',
       ParamSpec('scale', 100.0, '1', 'C / nominal C', low=1.0, high=1e6)),
    _t('oil_step', 'hydraulic', 'hydraulics', _PLANT,
       'oil temperature step (faster than any ramp): b(T) of eq 1 and the orifice flows',
       ParamSpec('step_c', -17.0, 'degC', 'added to the oil temperature (the result must stay '
                 'within the oil model range, -20 to 100 degC)', low=-120.0, high=120.0)),
    _t('wire_drop', 'wire', 'wire', CONSUMED_WIRES + ('*',),
       'messages of a wire lost (every consumer alike); target * = every wire',
       ParamSpec('rate', 0.01, '1', 'fraction of the messages lost', **_RATE)),
    _t('wire_delay', 'wire', 'wire', CONSUMED_WIRES + ('*',),
       'messages of a wire delivered late; target * = every wire',
       ParamSpec('samples', 2, '1', 'added delay (samples)', low=1.0, high=1000.0)),
    _t('wire_duplicate', 'wire', 'wire', CONSUMED_WIRES + ('*',),
       'messages of a wire delivered twice; target * = every wire',
       ParamSpec('rate', 1.0, '1', 'fraction of the messages duplicated', **_RATE)),
    _t('crash', 'crash', 'crash', BLOCKS,
       'the block stops (no outputs) for the duration, then restarts from its initial state'),
)}


def fault_type(name: str) -> FaultType:
    """Return the :class:`FaultType` called ``name`` or raise ValueError naming the choices."""
    try:
        return FAULT_TYPES[name]
    except (KeyError, TypeError):
        raise ValueError(f'fault {name!r} not allowed: one of {", ".join(FAULT_TYPES)}') \
            from None


@dataclass(frozen=True)
class Fault:
    """
    One injected fault: type ``name``, ``target``, parameters, ``start_s``, ``duration_s``.

    ``params`` holds every parameter of the type (defaults filled in), as sorted
    ``(name, value)`` pairs (the fault is hashable). Active at sample ``k`` for
    ``k_start <= k < k_end`` with ``k_start = ceil(start_s / Ts)`` and
    ``k_end = k_start + round(duration_s / Ts)`` (no end when ``duration_s`` is None).
    ``seed`` seeds the fault's random draws. Build one with :func:`make_fault`.
    """

    name: str
    target: str
    params: Tuple[Tuple[str, Any], ...] = ()
    start_s: float = 0.0
    duration_s: Optional[float] = None
    seed: int = 0

    @property
    def ftype(self) -> FaultType:
        """Return the fault's :class:`FaultType`."""
        return FAULT_TYPES[self.name]

    @property
    def kind(self) -> str:
        """Return the kind: sensor, wire, actuator, hydraulic or crash."""
        return FAULT_TYPES[self.name].kind

    def param(self, name: str) -> Any:
        """Return the value of parameter ``name``."""
        for n, v in self.params:
            if n == name:
                return v
        raise KeyError(f'fault {self.name} has no parameter {name!r}')

    @property
    def label(self) -> str:
        """Return ``name@target`` (with the parameters that differ from the defaults)."""
        specs = self.ftype.specs
        diff = [f'{n}={v:g}' if isinstance(v, float) else f'{n}={v}'
                for n, v in self.params if v != specs[n].default]
        return f'{self.name}@{self.target}' + (f'({", ".join(diff)})' if diff else '')

    def start_sample(self, period: float) -> int:
        """Return the first sample index at which the fault is active."""
        return int(math.ceil(self.start_s / period - 1e-9))

    def end_sample(self, period: float) -> Optional[int]:
        """Return the first sample index at which it is no longer active (None: never)."""
        if self.duration_s is None:
            return None
        return self.start_sample(period) + int(round(self.duration_s / period))

    def active_at(self, time: float, period: float) -> bool:
        """Return True when the fault is active at core time ``time``."""
        k = round(time / period)
        end = self.end_sample(period)
        return k >= self.start_sample(period) and (end is None or k < end)

    @property
    def hosts(self) -> Tuple[str, ...]:
        """Return the blocks that apply the fault (a wire fault: the wire's producer)."""
        model = self.ftype.model
        if model == 'wire':
            wires = CONSUMED_WIRES if self.target == '*' else (self.target,)
            return tuple(dict.fromkeys(WIRES[w].producer for w in wires))
        return (self.target,)

    def wires(self) -> Tuple[str, ...]:
        """Return the wire keys a wire fault applies to (empty for other faults)."""
        if self.ftype.model != 'wire':
            return ()
        return CONSUMED_WIRES if self.target == '*' else (self.target,)

    def to_entry(self) -> Dict[str, Any]:
        """Return the fault as a scenario-file entry (see :func:`load_faults`)."""
        entry = {'fault': self.name, 'target': self.target, 'start_s': self.start_s,
                 'duration_s': self.duration_s, 'seed': self.seed}
        entry.update(dict(self.params))
        return entry


def make_fault(name: str, target: Optional[str] = None, start_s: float = 0.0,
               duration_s: Optional[float] = None, seed: int = 0, **params) -> Fault:
    """
    Build a validated :class:`Fault` (ValueError naming the field and the allowed values).

    ``target`` defaults to the type's first target; unknown parameters are refused.
    """
    ft = fault_type(name)
    if target is None:
        target = ft.targets[0]
    if target not in ft.targets:
        raise ValueError(f'fault {name}: target={target!r} not allowed: one of '
                         f'{", ".join(ft.targets)}')
    if isinstance(start_s, bool) or not isinstance(start_s, (int, float)) or \
            not (math.isfinite(start_s) and start_s >= 0.0):
        raise ValueError(f'fault {name}: start_s={start_s!r} out of range: allowed [0, inf) s')
    if duration_s is not None and (isinstance(duration_s, bool)
                                   or not isinstance(duration_s, (int, float))
                                   or not (math.isfinite(duration_s) and duration_s > 0.0)):
        raise ValueError(f'fault {name}: duration_s={duration_s!r} out of range: allowed '
                         '(0, inf) s, or null (to the end)')
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f'fault {name}: seed={seed!r} out of range: allowed integers [0, inf)')
    unknown = sorted(set(params) - set(ft.specs))
    if unknown:
        allowed = ', '.join(ft.specs) if ft.specs else 'none'
        raise ValueError(f'fault {name}: unknown parameter(s) {", ".join(unknown)}; '
                         f'allowed: {allowed}')
    values = []
    for pname, spec in ft.specs.items():
        try:
            values.append((pname, spec.check(params.get(pname, spec.default))))
        except ValueError as exc:
            raise ValueError(f'fault {name}: {exc}') from None
    return Fault(name, target, tuple(sorted(values)), float(start_s),
                 None if duration_s is None else float(duration_s), int(seed))


def _detector_names(fault) -> Tuple[str, ...]:
    return (f'{fault.target}_' + fault.name[len('detector_'):],)


def _wire_names(suffix: str):
    return lambda fault: tuple(f'{w}_{suffix}' for w in fault.wires())


#: What the monitors of :mod:`ceva_ros.core.monitors` name for each fault type, by name:
#: ``fault -> monitor fault names`` (a type not listed: none; the monitors stay silent).
DETECTIONS: Dict[str, Callable[['Fault'], Tuple[str, ...]]] = {
    'laser_noise': lambda f: ('laser_noise',),
    'laser_bias': lambda f: ('laser_bias',),
    'laser_gain': lambda f: ('laser_gain',),
    'laser_resolution': lambda f: ('laser_resolution',),
    # a dropout held at a rate 1 is a span: named laser_stuck as well
    'laser_dropout': lambda f: ('laser_dropout',) if f.param('mode') == 'nan' else
    ('laser_held', 'laser_stuck'),
    'laser_stuck': lambda f: ('laser_stuck', 'laser_held'),
    # stuck open and missed edges are told apart by how many strokes in a row had no
    # contact: either name identifies both
    'detector_stuck_open': lambda f: (f'{f.target}_stuck_open', f'{f.target}_missed_edge'),
    'detector_missed': lambda f: (f'{f.target}_stuck_open', f'{f.target}_missed_edge'),
    'detector_stuck_closed': _detector_names,
    'detector_chatter': _detector_names,
    'detector_delay': _detector_names,
    'wire_drop': _wire_names('dropped'),
    'wire_delay': _wire_names('delayed'),
    'wire_duplicate': _wire_names('duplicated'),
    'crash': lambda f: tuple(f'{w}_lost' for w in outputs_of(f.target) if WIRES[w].consumers),
    'servo_stuck': lambda f: ('valve_no_response',),
}


def expected_detections(fault: Fault) -> Tuple[str, ...]:
    """
    Return the monitor fault names that identify ``fault`` (:data:`DETECTIONS`).

    Empty for faults no monitor looks for (actuator and hydraulic faults, except a stuck
    spool: ``valve_no_response``; the sensor and wire monitors must stay silent under them). A
    laser dropout held at a rate 1 is a span, named ``laser_stuck`` as well; a detector stuck
    open and missed edges are told apart by how many strokes in a row had no contact, so either
    name identifies both.
    """
    names = DETECTIONS.get(fault.name)
    return names(fault) if names is not None else ()


# -- scenario files -------------------------------------------------------------------------------
def load_faults(path_or_text) -> List[Fault]:
    """
    Read a fault scenario: a YAML file (path) or YAML text; return the faults in file order.

    The document is a list of entries (or a mapping whose ``faults`` key holds the list), each a
    mapping with ``fault`` (a name of :data:`FAULT_TYPES`), ``start_s`` (s, default 0),
    ``duration_s`` (s, or null / absent: to the end), optional ``target`` (a block or wire key
    the fault allows; default its first) and ``seed`` (integer), and the fault's parameters::

        - {fault: laser_noise, start_s: 1.0, duration_s: 0.5, std_m: 5.0e-6}
        - {fault: wire_drop, target: servo_command, start_s: 2.0, rate: 0.01}
        - {fault: crash, target: ecu_timing_generator, start_s: 3.0, duration_s: 0.2}

    A bad entry raises ValueError naming the entry (its number, 1 = the first, and its index),
    the field and the allowed values. A file that holds no fault (zero bytes, only comments or
    blank lines, an empty list, ``faults:`` with nothing under it) is refused the same way,
    naming the file and which of these it is: a scenario file is given to inject faults, so an
    empty one is a mistake (YAML text may be empty: no faults).
    """
    import yaml
    text, where = _read(path_or_text)
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        at = f' line {mark.line + 1}' if mark is not None else ''
        raise ValueError(f'{where}:{at} not valid YAML ({getattr(exc, "problem", exc)})') \
            from None
    is_file = where != 'faults'
    if doc is None:
        if is_file:
            raise ValueError(f'{where}: {_emptiness(text)}, no fault entries (a scenario file '
                             'lists at least one, docs/faults.md)')
        return []
    if isinstance(doc, dict):
        if set(doc) != {'faults'}:
            raise ValueError(f'{where}: expected a list of fault entries (or a mapping with the '
                             f'single key faults), got keys {", ".join(map(str, doc))}')
        doc = doc['faults'] or []
    if not isinstance(doc, list):
        raise ValueError(f'{where}: expected a list of fault entries, got {type(doc).__name__}')
    if not doc and is_file:
        raise ValueError(f'{where}: an empty list of faults, no fault entries (a scenario '
                         'file lists at least one, docs/faults.md)')
    return [_entry(i, e, where) for i, e in enumerate(doc)]


def _emptiness(text: str) -> str:
    """Say what a YAML text whose document is null is: empty, blank, comments, a null."""
    if not text:
        return 'empty file (0 bytes)'
    lines = [line.strip() for line in text.splitlines()]
    if not any(lines):
        return 'only blank lines'
    if all(not line or line.startswith('#') for line in lines):
        return 'only comments'
    return 'an empty YAML document'


def _read(path_or_text) -> Tuple[str, str]:
    if isinstance(path_or_text, os.PathLike):
        path_or_text = os.fspath(path_or_text)
    if not isinstance(path_or_text, str):
        raise ValueError(f'faults: expected a path or YAML text, got '
                         f'{type(path_or_text).__name__}')
    s = path_or_text
    looks_like_text = '\n' in s or s.lstrip().startswith(('-', '[', '{')) or s.strip() == ''
    if not looks_like_text:
        try:
            with open(s, encoding='utf-8') as f:
                return f.read(), f'faults file {s}'
        except FileNotFoundError:
            raise ValueError(f'faults file {s}: no such file') from None
        except IsADirectoryError:
            raise ValueError(f'faults file {s}: is a directory') from None
        except UnicodeDecodeError:
            raise ValueError(f'faults file {s}: not UTF-8 text') from None
        except OSError as exc:
            raise ValueError(f'faults file {s}: cannot read ({exc.strerror or exc})') from None
    return s, 'faults'


def _entry(i: int, e: Any, where: str) -> Fault:
    head = f'{where}: entry {i + 1} (index {i})'
    if not isinstance(e, dict):
        raise ValueError(f'{head}: expected a mapping with fields fault, start_s, duration_s, '
                         f'..., got {type(e).__name__}')
    if 'fault' not in e:
        raise ValueError(f'{head}: field fault missing; allowed values: '
                         f'{", ".join(FAULT_TYPES)}')
    name = e['fault']
    if name not in FAULT_TYPES:
        raise ValueError(f'{head}: field fault={name!r} not allowed; allowed values: '
                         f'{", ".join(FAULT_TYPES)}')
    ft = FAULT_TYPES[name]
    params = {k: v for k, v in e.items() if k not in ENTRY_FIELDS}
    for key in params:
        if key not in ft.specs:
            allowed = ', '.join(ENTRY_FIELDS + tuple(ft.specs))
            raise ValueError(f'{head} ({name}): unknown field {key!r}; allowed fields: '
                             f'{allowed}')
    target = e.get('target', ft.targets[0])
    if target not in ft.targets:
        raise ValueError(f'{head} ({name}): field target={target!r} not allowed; allowed '
                         f'values: {", ".join(ft.targets)}')
    start = e.get('start_s', 0.0)
    if isinstance(start, bool) or not isinstance(start, (int, float)) or \
            not (math.isfinite(start) and start >= 0):
        raise ValueError(f'{head} ({name}): field start_s={start!r} out of range; allowed '
                         'values: a number in [0, inf) s')
    duration = e.get('duration_s')
    if duration is not None and (isinstance(duration, bool)
                                 or not isinstance(duration, (int, float))
                                 or not (math.isfinite(duration) and duration > 0)):
        raise ValueError(f'{head} ({name}): field duration_s={duration!r} out of range; '
                         'allowed values: a number in (0, inf) s, or null (to the end)')
    seed = e.get('seed', 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f'{head} ({name}): field seed={seed!r} not allowed; allowed values: '
                         'an integer >= 0')
    for key, value in params.items():
        try:
            ft.specs[key].check(value)
        except ValueError as exc:
            raise ValueError(f'{head} ({name}): field {key}: {exc}') from None
    return make_fault(name, target, float(start), None if duration is None else
                      float(duration), seed, **params)


def dump_faults(faults: Iterable[Fault]) -> str:
    """Return the faults as scenario-file YAML text (:func:`load_faults` reads it back)."""
    import yaml
    return yaml.safe_dump([f.to_entry() for f in faults], sort_keys=False)


# -- node parameters ------------------------------------------------------------------------------
def hosted_types(block: str) -> Tuple[FaultType, ...]:
    """Return the fault types a block applies itself (its own hardware or its output wires)."""
    out = []
    outputs = set(outputs_of(block)) & set(CONSUMED_WIRES)
    for ft in FAULT_TYPES.values():
        if ft.model == 'crash':
            continue
        if ft.model == 'wire':
            if outputs:
                out.append(ft)
        elif block in ft.targets:
            out.append(ft)
    return tuple(out)


def parameter_specs(block: str, prefix: str = 'fault.') -> List[ParamSpec]:
    """
    Return the node parameters of the faults a block hosts (run-time injection).

    Per hosted type ``T``: ``fault.T.enabled`` (bool), each parameter ``fault.T.<name>`` with
    its spec, and for wire faults ``fault.T.wires`` (comma-separated output wire keys of the
    block; empty = every output). A crash is not a parameter (kill the process).
    """
    specs = []
    for ft in hosted_types(block):
        base = f'{prefix}{ft.name}.'
        specs.append(ParamSpec(base + 'enabled', False, '1', f'inject: {ft.description}'))
        for s in ft.specs.values():
            specs.append(ParamSpec(base + s.name, s.default, s.unit, s.description, s.low,
                                   s.high, s.low_exclusive, s.high_exclusive, s.choices))
        if ft.model == 'wire':
            outs = ', '.join(w for w in outputs_of(block) if w in CONSUMED_WIRES)
            specs.append(ParamSpec(base + 'wires', '', '1', 'comma-separated output wires '
                                   f'({outs}); empty = every one'))
    return specs


def faults_from_parameters(block: str, values: Mapping[str, Any], start_s: float = 0.0,
                           prefix: str = 'fault.') -> List[Fault]:
    """
    Return the enabled faults of a block's fault parameters (see :func:`parameter_specs`).

    ``values`` maps parameter names to values (missing names take their defaults); every
    enabled fault starts at ``start_s`` and has no end.
    """
    out = []
    for ft in hosted_types(block):
        base = f'{prefix}{ft.name}.'
        if not values.get(base + 'enabled', False):
            continue
        params = {n: values[base + n] for n in ft.specs if base + n in values}
        if ft.model == 'wire':
            mine = [w for w in outputs_of(block) if w in CONSUMED_WIRES]
            given = [w.strip() for w in str(values.get(base + 'wires', '')).split(',')
                     if w.strip()]
            for w in given:
                if w not in mine:
                    raise ValueError(f'parameter {base}wires={values[base + "wires"]!r}: '
                                     f'{w!r} not allowed: one of {", ".join(mine)}')
            for w in given or mine:
                out.append(make_fault(ft.name, w, start_s, **params))
        else:
            out.append(make_fault(ft.name, block, start_s, **params))
    return out
