"""
Generate ``config/<node>.yaml`` from the ParamSpecs: ``python -m ceva_ros.nodes.configgen [DIR]``.

Every file is keyed ``/**:`` and lists each parameter of the node at its default with its unit,
range and whether it is read-only. ``test/test_ros_executables.py`` fails when a file no longer
matches the specs (a core's default changed): re-run this module then.
"""

import os
import sys
from typing import Dict, List, Tuple

from ceva_ros.ros.params import params_yaml, prefixed


def config_files() -> Dict[str, Tuple[str, List]]:
    """Map file stem -> (title, specs) of every node's params file."""
    from ceva_ros.core.controller import CONTROLLER_SPECS
    from ceva_ros.core.ecu import ECU_SPECS
    from ceva_ros.core.identifier import IDENTIFIER_SPECS
    from ceva_ros.core.plant import PLANT_SPECS
    from ceva_ros.core.sensors import DETECTOR_SPECS, LASER_SPECS
    from ceva_ros.core.emulator import EMULATOR_SPECS, LASER_PREFIX
    from ceva_ros.core.topology import inputs_of
    from ceva_ros.ros.base_node import BASE_SPECS, BLOCK_CLASS_SPEC
    from ceva_ros.ros.faults import node_fault_specs

    def faults(block):
        return node_fault_specs(block, inputs_of(block))
    base = list(BASE_SPECS) + [BLOCK_CLASS_SPEC]
    return {
        'plant_emulator': (
            'plant_emulator: CEVA plant (eqs 1-5) and laser sensor (Table 1)',
            base + list(EMULATOR_SPECS) + list(PLANT_SPECS.values())
            + prefixed(LASER_SPECS.values(), LASER_PREFIX) + faults('plant_emulator')),
        'detector': (
            'open_detector / close_detector (Figure 11, eq 15); kind is set by the executable',
            base + prefixed(DETECTOR_SPECS.values(), exclude=('kind',))
            + faults('open_detector')),
        'damping_identifier': ('damping_identifier (eqs 6-12)',
                               base + list(IDENTIFIER_SPECS.values())
                               + faults('damping_identifier')),
        'timing_controller': ('timing_controller (eqs 13-15, Table 2)',
                              base + prefixed(CONTROLLER_SPECS.values(),
                                              exclude=('sample_time_s',))
                              + faults('timing_controller')),
        'ecu_timing_generator': ('ecu_timing_generator (eq 13)',
                                 base + prefixed(ECU_SPECS.values(),
                                                 exclude=('sample_time_s',))
                                 + faults('ecu_timing_generator')),
    }


def render() -> Dict[str, str]:
    """Map file name -> YAML text."""
    return {f'{stem}.yaml': params_yaml(title, specs)
            for stem, (title, specs) in config_files().items()}


def main(argv=None) -> int:
    """Write every params file into DIR (default: ./config)."""
    argv = sys.argv[1:] if argv is None else argv
    out = argv[0] if argv else 'config'
    os.makedirs(out, exist_ok=True)
    for name, text in render().items():
        with open(os.path.join(out, name), 'w') as f:
            f.write(text)
        print(os.path.join(out, name))
    return 0


if __name__ == '__main__':
    sys.exit(main())
