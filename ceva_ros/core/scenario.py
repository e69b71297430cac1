"""
A bench run's scenario and the desired events it is judged against (section 4.2).

:class:`Scenario` is one run of the bench: oil temperature (or a cold-start ramp), engine speed,
cycles, controller mode and the blocks' configuration overrides;
:func:`ceva_ros.core.wiring.scenario_parameters` maps it to each block's parameter values.
:class:`Reference` holds what the 40 degC open-loop valve does (the desired opening and closing
times the ECU schedules, eq 13, and the elapsed times of eq 15's Delta t_desired);
:func:`ceva_ros.core.bench.reference_for` measures it on the bench.
"""

from dataclasses import asdict, dataclass, field
import math
from typing import Any, Dict, Optional

from ceva_ros.core.controller import MODES
from ceva_ros.core.emulator import oil_temperature

#: The 40 degC open-loop valve is the desired profile (section 4.2).
REFERENCE_TEMP_C = 40.0


@dataclass(frozen=True)
class Scenario:
    """
    One bench run: oil temperature (or a cold-start ramp), engine speed, cycles, controller.

    ``ramp_to_c``: when set, the oil warms linearly from ``oil_temp_c`` to ``ramp_to_c`` over
    ``ramp_s`` seconds (a cold start), then stays there. Config overrides are dicts of field
    names of the respective core configs.
    """

    oil_temp_c: float = 40.0
    rpm: float = 1000.0
    cycles: int = 20
    controller: str = 'open-loop'
    model: str = 'nonlinear'
    ramp_to_c: Optional[float] = None
    ramp_s: float = 0.0
    sample_time_s: float = 1e-3
    plant: Dict[str, Any] = field(default_factory=dict)
    identifier: Dict[str, Any] = field(default_factory=dict)
    control: Dict[str, Any] = field(default_factory=dict)
    ecu: Dict[str, Any] = field(default_factory=dict)
    laser: Dict[str, Any] = field(default_factory=dict)
    detector: Dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if self.controller not in MODES:
            raise ValueError(f'parameter controller={self.controller!r} not allowed: one of '
                             f'{", ".join(MODES)}')
        if not (isinstance(self.cycles, int) and self.cycles >= 1):
            raise ValueError(f'parameter cycles={self.cycles!r} out of range: allowed [1, inf)')
        if not (self.rpm > 0 and math.isfinite(self.rpm)):
            raise ValueError(f'parameter rpm={self.rpm!r} out of range: allowed (0, inf) rpm')
        if self.ramp_to_c is not None and not self.ramp_s > 0:
            raise ValueError(f'parameter ramp_s={self.ramp_s!r} out of range: a ramp needs '
                             '(0, inf) s')

    def temperature(self, t: float) -> float:
        """Oil temperature at time t (degC)."""
        return oil_temperature(t, self.oil_temp_c, self.ramp_to_c, self.ramp_s)

    def to_dict(self) -> Dict[str, Any]:
        """Plain dict (JSON-friendly)."""
        return asdict(self)


@dataclass(frozen=True)
class Reference:
    """What the 40 degC open-loop valve does: the desired events of section 4.2."""

    opening_time_s: float   # command edge -> full lift (plant truth)
    closing_time_s: float   # command edge -> seat (plant truth)
    opening_elapsed_s: float  # as the open detector measures it (whole samples)
    closing_elapsed_s: float  # as the close detector measures it
