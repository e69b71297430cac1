"""
Fault injection: what can fail on the bench, declared once, and pure models of each failure.

Two jobs, two modules, importable from here as well:

* :mod:`ceva_ros.core.faultspec`: the fault types (:data:`FAULT_TYPES`: laser, open / close
  detectors, servo valve, hydraulics, wires, a crashed block) with their parameters, targets
  and descriptions; a :class:`Fault` (type, target, parameters, start, duration, seed);
  scenario files (:func:`load_faults`, :func:`dump_faults`); the node parameters of run-time
  injection (:func:`parameter_specs`, :func:`faults_from_parameters`); what the monitors name
  for each type (:data:`DETECTIONS`, :func:`expected_detections`);
* :mod:`ceva_ros.core.faultmodels`: the models that apply them, sample by sample, with explicit
  state and counter-based randomness (:class:`FaultSet`, one per block; the registries of the
  laser, detector, servo valve, hydraulic and wire models).
"""

from ceva_ros.core.faultmodels import (  # noqa: F401
    CONDITION_MODELS, DETECTOR_MODELS, fault_sets, FaultSet, LASER_MODELS, NOMINAL_CONDITIONS,
    normal, SERVO_MODELS, stream_of, uniform, WIRE_MODELS)
from ceva_ros.core.faultspec import (  # noqa: F401
    CONSUMED_WIRES, DETECTIONS, DETECTORS, dump_faults, ENTRY_FIELDS, expected_detections, Fault,
    fault_type, FAULT_TYPES, faults_from_parameters, FaultType, hosted_types, KINDS, load_faults,
    make_fault, parameter_specs)
