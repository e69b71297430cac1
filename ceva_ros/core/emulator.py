"""
The plant emulator block: the CEVA plant of eqs (1)-(5), its oil temperature and its laser.

What the bench's hardware side does each sample, in one core object shared by the offline bench
(:class:`ceva_ros.core.bench.Bench`) and the plant emulator node: the oil temperature of the
sample (constant, or the cold-start ramp), one plant update with the command of the previous
sample, the laser reading of the new lift, and the servo valve's safe state.

Sample timing (docs/architecture.md): the output of sample ``k`` is the state at ``k * Ts``
after integrating the command of sample ``k - 1`` over ``[(k - 1) Ts, k Ts)``; the first sample
is the rest state (valve seated, servo de-energised).

Safe state: a command of ``None`` means the command wire is lost (stale or invalid); the servo
valve is then de-energised (0 V: the spring and the return chamber close the valve) and
``command_lost`` is set on the output until a command arrives again.
"""

import math
from typing import Any, Mapping, NamedTuple, Optional, Union

from ceva_ros.core.oil import OIL_SPECS
from ceva_ros.core.paramspec import ParamSpec
from ceva_ros.core.plant import CevaPlant, PLANT_SPECS, PlantParams, PROFILES
from ceva_ros.core.sensors import LaserConfig, LaserSensor

#: Parameters of the emulator beyond the plant's and the laser's (the node declares them too).
EMULATOR_SPECS = (
    ParamSpec('oil_temp_c', 40.0, 'degC', 'oil temperature (settable at run time: cold start)',
              low=OIL_SPECS['t_min_c'].default, high=OIL_SPECS['t_max_c'].default),
    ParamSpec('oil_ramp_to_c', 40.0, 'degC', 'cold start: the oil warms linearly from '
              'oil_temp_c to this over oil_ramp_s (from the first sample)',
              low=OIL_SPECS['t_min_c'].default, high=OIL_SPECS['t_max_c'].default,
              read_only=True),
    ParamSpec('oil_ramp_s', 0.0, 's', 'duration of the cold-start ramp (0 = no ramp)',
              low=0.0, high=1e6, read_only=True),
    ParamSpec('model', 'nonlinear', '1', 'plant model: nonlinear (eqs 2-4) or linear (eqs 1, 5)',
              choices=('nonlinear', 'linear'), read_only=True),
    ParamSpec('profile', 'effective', '1', 'parameter profile (docs/calibration.md)',
              choices=PROFILES, read_only=True),
)

#: Prefix of the laser's parameters among the emulator's (``laser.noise_std_m``).
LASER_PREFIX = 'laser.'
#: Build a NamedTuple from a tuple of its fields without its Python-level ``__new__`` (hot path).
_new = tuple.__new__


def oil_temperature(t: float, oil_temp_c: float, ramp_to_c: Optional[float],
                    ramp_s: float) -> float:
    """Oil temperature at time ``t``: ``oil_temp_c``, or the linear cold-start ramp from it."""
    if ramp_to_c is None or ramp_s <= 0.0:
        return oil_temp_c
    f = min(max(t / ramp_s, 0.0), 1.0)
    return oil_temp_c + f * (ramp_to_c - oil_temp_c)


class EmulatorOutput(NamedTuple):
    """
    One sample of the emulated hardware (truth, plus the laser's reading).

    Event times are on the caller's time axis (nan when none in this sample);
    ``landing_velocity_mps`` is the seat impact speed of this sample (nan if none),
    ``last_landing_mps`` the magnitude of the last one ever (0 before the first).
    """

    lift_m: float
    velocity_mps: float
    p1_pa: float
    p2_pa: float
    seated: bool
    full_open: bool
    net_hydraulic_force_n: float
    oil_temp_c: float
    full_lift_time_s: float
    seat_time_s: float
    landing_velocity_mps: float
    last_landing_mps: float
    laser_m: float
    command_lost: bool
    #: oil the supply delivered during the sample (m^3, eq 4's q_s1 + q_s2 integrated; the
    #: hydraulic energy is supply pressure times it); nan for the linear model
    supplied_volume_m3: float = 0.0


class PlantEmulator:
    """
    Plant, oil temperature and laser of one valve (see the module docstring).

    ``values`` are the emulator's parameter values by name (the node's parameters: the plant's
    :data:`ceva_ros.core.plant.PLANT_SPECS`, :data:`EMULATOR_SPECS` and the laser's prefixed
    ``laser.``); missing names take their defaults.
    """

    def __init__(self, values: Optional[Mapping[str, Any]] = None):
        v = dict(values or {})
        self.profile = v.get('profile', 'effective')
        plant_values = {n: v[n] for n in PLANT_SPECS if n in v}
        self.params = PlantParams.profile(self.profile, **plant_values)
        self.oil_temp_c0 = float(v.get('oil_temp_c', 40.0))
        ramp_s = float(v.get('oil_ramp_s', 0.0))
        self.ramp_s = ramp_s
        self.ramp_to_c = float(v.get('oil_ramp_to_c', 40.0)) if ramp_s > 0.0 else None
        self.plant = CevaPlant(self.params, oil_temp_c=self.oil_temp_c0,
                               model=v.get('model', 'nonlinear'))
        laser = {n[len(LASER_PREFIX):]: x for n, x in v.items() if n.startswith(LASER_PREFIX)}
        self.laser = LaserSensor(LaserConfig.from_dict(laser))
        self._ideal_laser = self.laser._ideal
        self._linear = self.plant.model == 'linear'
        self._max_lift_m = self.params.max_lift_m
        self._a1, self._a2 = self.params.area_1_m2, self.params.area_2_m2
        self.started = False
        self._fast = None
        self.command_lost = False
        self.last_landing_mps = 0.0

    def warm_up(self) -> None:
        """
        Compile / load every kernel of the model now, not in a 1 ms tick of the running bench.

        A throw-away plant runs one whole stroke (open, full lift, close, seat impact): the
        numba kernels of each phase compile (or load from their cache) on first use, which
        would otherwise stall the first closing of the real run by tens of milliseconds.
        """
        plant = CevaPlant(self.params, oil_temp_c=self.plant.oil_temp_c, model=self.plant.model)
        ts = 1e-3
        for k in range(120):
            plant.update(k * ts, ts, 12.0 if k < 40 else 0.0)

    def set_oil_temp(self, oil_temp_c: float) -> None:
        """Apply a run-time change of ``oil_temp_c`` (ignored while a cold-start ramp runs)."""
        self.oil_temp_c0 = float(oil_temp_c)
        if self.ramp_to_c is None:
            self.plant.oil_temp_c = self.oil_temp_c0
        if self.started:
            self._fast_path()

    def _fast_path(self) -> None:
        """
        Set up :meth:`update`'s short path for the common case, or none.

        The nonlinear plant (``CevaPlant.advance``), a constant oil temperature (no cold-start
        ramp) and an ideal laser (which reads the lift itself); the plant object it was made
        for, so that a plant swapped in is never stepped through the old one.
        """
        self._fast = None
        if not self._linear and self.ramp_to_c is None and self._ideal_laser:
            self._fast = self._step(self.oil_temp_c0, False)

    def _step(self, temp: float, lost: bool) -> tuple:
        """Return what a nonlinear sample of :meth:`update` needs (plant, oil, laser, ...)."""
        plant = self.plant
        return (plant, plant.advance, self._max_lift_m, self._a1, self._a2, temp,
                None if self._ideal_laser else self.laser.update, lost)

    def temperature(self, t: float) -> float:
        """Oil temperature at time ``t`` of the emulator's schedule."""
        return oil_temperature(t, self.oil_temp_c0, self.ramp_to_c, self.ramp_s)

    def update(self, time: float, period: float, command_v: Optional[float]) -> EmulatorOutput:
        """
        Sample at ``time``: integrate ``command_v`` (the previous sample's) over ``period``.

        The first call returns the rest state (nothing integrated). ``command_v`` None: the
        command wire is lost, the servo valve is de-energised (0 V, see the module docstring).
        """
        step = self._fast  # the common sample: constant oil, ideal laser, a command
        if step is None or command_v is None or step[0] is not self.plant:
            step = self._general(time, period, command_v)
            if step.__class__ is EmulatorOutput:  # the first sample, or the linear model
                return step
            if command_v is None:
                command_v = 0.0
        # the state and events as lists, without the plant's own output record
        plant, advance, max_lift, a1, a2, temp, laser_update, lost = step
        y, mode, ev = advance(time - period, period, command_v)
        x, v, p1, p2, _ = y
        if mode:  # at rest on a stop: MODE_SEAT 1 (x = 0) or MODE_TOP 2 (x = max lift)
            v = 0.0
            seated = mode == 1
            full_open = not seated
        else:
            seated = x <= 0.0
            full_open = x >= max_lift
        landing = ev[1]
        if landing == landing:  # not nan: an impact in this sample
            self.last_landing_mps = abs(landing)
        self.command_lost = lost
        # an ideal laser (Table 1's default) reads the lift itself
        return _new(EmulatorOutput, (
            x, v, p1, p2, seated, full_open, p1 * a1 - p2 * a2, temp, ev[2], ev[0], landing,
            self.last_landing_mps, x if laser_update is None else laser_update(time, period, x),
            lost, ev[6]))

    def _general(self, time: float, period: float,
                 command_v: Optional[float]) -> Union[EmulatorOutput, tuple]:
        """
        :meth:`update` of any sample but the common one.

        Returns the output of the first sample and of the linear model, else what the nonlinear
        sample needs (:meth:`_step`): the oil temperature of the cold-start ramp, a laser with
        noise or resolution, the command wire lost.
        """
        lost = command_v is None
        self.command_lost = lost
        if lost:
            command_v = 0.0
        plant = self.plant
        if self.ramp_to_c is None:
            temp = self.oil_temp_c0  # the plant's already (set_oil_temp)
        else:
            temp = self.temperature(time)
            if temp != plant.oil_temp_c:
                plant.oil_temp_c = temp
        nan = math.nan
        if not self.started:
            self.started = True
            self._fast_path()
            y = plant.state.y
            x, v, p1, p2 = (float(y[i]) for i in range(4))
            return EmulatorOutput(
                x, v, p1, p2, True, False, p1 * self._a1 - p2 * self._a2, temp,
                nan, nan, nan, self.last_landing_mps, self.laser.update(time, period, x),
                self.command_lost)
        if not self._linear:
            return self._step(temp, lost)
        out = plant.update(time - period, period, command_v)
        landing = out.landing_velocity_mps
        if landing == landing:  # not nan: an impact in this sample
            self.last_landing_mps = abs(landing)
        x = out.lift_m
        laser = x if self._ideal_laser else self.laser.update(time, period, x)
        return _new(EmulatorOutput, (
            x, out.velocity_mps, out.p1_pa, out.p2_pa, out.seated, out.full_open,
            out.p1_pa * self._a1 - out.p2_pa * self._a2, temp, out.full_lift_time_s,
            out.seat_time_s, landing, self.last_landing_mps, laser, lost, math.nan))
