"""
The wiring of the bench's six blocks (Figure 11) and a scenario's configuration of each.

The blocks and wires themselves are :mod:`ceva_ros.core.topology` (re-exported here); this
module adds what each block is built from.

Written once, used by the offline bench (:class:`ceva_ros.core.bench.Bench`), by the node graph
(the nodes build their cores with the ``make_*`` functions below, the harness passes
:func:`scenario_parameters` as node parameters) and by the topic map (a signal's publisher and
subscribers are the wire's producer and consumers).

Every wire carries the value of the previous sample: a block at sample ``k`` sees what its
producers published at ``k - 1`` (docs/architecture.md).
"""

from typing import Any, Dict, Mapping, Optional

from ceva_ros.core.controller import ControllerConfig, TimingController
from ceva_ros.core.ecu import EcuConfig, EcuTimingGenerator
from ceva_ros.core.emulator import LASER_PREFIX, PlantEmulator
from ceva_ros.core.identifier import DampingIdentifier, IdentifierConfig
from ceva_ros.core.plant import PLANT_SPECS
from ceva_ros.core.sensors import DetectorConfig, EventDetector, LASER_SPECS
from ceva_ros.core.topology import BLOCKS, inputs_of, outputs_of, Wire, WIRES  # noqa: F401


def scenario_parameters(scenario, reference) -> Dict[str, Dict[str, Any]]:
    """
    Parameter values of each block for a scenario (what differs from the defaults).

    Keys are the block names of :data:`BLOCKS` plus ``'*'`` (every block: the sample time).
    Names are those the nodes declare (``laser.`` prefixed for the plant emulator's laser), so
    the same dicts configure the offline bench's cores and the node graph's nodes.
    ``reference`` is the scenario's :class:`ceva_ros.core.bench.Reference` (the desired
    opening and closing times the ECU schedules).
    """
    sc = scenario
    for what, given, known in (
            ('plant', sc.plant, PLANT_SPECS), ('laser', sc.laser, LASER_SPECS),
            ('ecu', sc.ecu, EcuConfig.SPECS), ('control', sc.control, ControllerConfig.SPECS),
            ('identifier', sc.identifier, IdentifierConfig.SPECS),
            ('detector', sc.detector, DetectorConfig.SPECS)):
        unknown = sorted(set(given) - set(known))
        if unknown:
            raise ValueError(f'scenario {what}: unknown parameter(s) {", ".join(unknown)}')
    plant = {'oil_temp_c': float(sc.oil_temp_c), 'model': sc.model}
    if sc.ramp_to_c is not None:
        plant.update(oil_ramp_to_c=float(sc.ramp_to_c), oil_ramp_s=float(sc.ramp_s))
    plant.update(sc.plant)
    plant.update({LASER_PREFIX + k: v for k, v in sc.laser.items()})
    ecu = {'rpm': float(sc.rpm), 'ref_opening_time_s': reference.opening_elapsed_s,
           'ref_closing_time_s': reference.closing_elapsed_s}
    ecu.update(sc.ecu)
    lead = ecu.get('lead_samples', EcuConfig().lead_samples)
    ctl = {'mode': sc.controller, 'lead_samples': int(lead)}
    if 'max_advance_s' in sc.ecu:  # the ECU's advance bound is the improved controller's too
        ctl['improved_max_advance_s'] = float(sc.ecu['max_advance_s'])
    ctl.update(sc.control)
    return {
        '*': {'Ts': float(sc.sample_time_s)},
        'plant_emulator': plant,
        'ecu_timing_generator': ecu,
        'timing_controller': ctl,
        'damping_identifier': dict(sc.identifier),
        'open_detector': dict(sc.detector),
        'close_detector': dict(sc.detector),
    }


def _only(values: Mapping[str, Any], config_cls, fixed: Optional[Dict[str, Any]] = None):
    """Build ``config_cls`` from the names of ``values`` it declares, plus ``fixed``."""
    out = {n: values[n] for n in config_cls.SPECS if n in values}
    out.update(fixed or {})
    return config_cls.from_dict(out)


def make_plant_emulator(values: Mapping[str, Any]) -> PlantEmulator:
    """Build the plant emulator core (plant, oil temperature, laser) from its parameter values."""
    return PlantEmulator(values)


def make_detector(values: Mapping[str, Any], kind: str) -> EventDetector:
    """Build an open or close detector (eq 15's Delta t_measured) from its parameter values."""
    return EventDetector(_only(values, DetectorConfig, {'kind': kind}))


def make_identifier(values: Mapping[str, Any]) -> DampingIdentifier:
    """Build the damping identifier (eqs 6-12) from its parameter values."""
    return DampingIdentifier(_only(values, IdentifierConfig))


def make_ecu(values: Mapping[str, Any], sample_time_s: float) -> EcuTimingGenerator:
    """Build the ECU timing generator (eq 13) from its parameter values and the sample time."""
    return EcuTimingGenerator(_only(values, EcuConfig, {'sample_time_s': sample_time_s}))


def make_controller(values: Mapping[str, Any], sample_time_s: float) -> TimingController:
    """Build the valve timing controller (eqs 13-15, Table 2) from its values and Ts."""
    return TimingController(_only(values, ControllerConfig, {'sample_time_s': sample_time_s}))
