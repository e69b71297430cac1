"""
The CEVA plant: valve, servo valve, hydraulics, snubber and stops (section 2, Table 1).

Two models share one interface, ``update(time, period, command_v) -> PlantOutput``, which advances
exactly one sample (internal sub-steps as accuracy needs):

* ``'nonlinear'``: eqs (1)-(4). Chamber pressures from the bulk modulus and the instantaneous
  chamber volumes, leakage between the chambers, orifice flows from the supply and to the tank
  with a viscosity-dependent discharge coefficient, servo valve with pure delay ``tau_delay`` and
  a first-order spool, hydraulic snubbers, mechanical stops with restitution
  (kernel: ``ceva_ros.core.hydraulics``).
* ``'linear'``: the simplified model of eqs (1) and (5), m x'' + b(T) x' + k x + F_p = u(t) with u
  the pulse force F_supply while the (delayed) command is on; exact zero-order-hold
  discretisation, stops applied at sample instants.

The command acts with a one-sample hold: the voltage given to ``update`` at time t drives the
servo valve over [t, t + period) after the servo's pure delay.
"""

import copy
from dataclasses import dataclass, field, fields, replace
import math
from typing import List, NamedTuple, Optional, Tuple

from ceva_ros.core import hydraulics as hy
from ceva_ros.core.oil import OilModel
from ceva_ros.core.paramspec import ParamSpec, spec_table, validate
import numpy as np

_POS = {'low': 0.0, 'low_exclusive': True}

PLANT_SPECS = spec_table([
    # Table 1 and nomenclature
    ParamSpec('moving_mass_kg', 0.05, 'kg', 'm: piston plus engine valve mass (Table 1)',
              high=10.0, **_POS),
    ParamSpec('spring_rate_n_per_m', 25000.0, 'N/m', 'k: valve spring constant, 25 N/mm',
              high=1e7, **_POS),
    ParamSpec('spring_preload_n', 50.0, 'N', 'F_p: preloaded spring force (Table 1)',
              low=0.0, high=1e4),
    ParamSpec('max_lift_m', 7.1e-3, 'm', 'maximum valve lift (Table 1)', high=0.05, **_POS),
    ParamSpec('piston_diameter_m', 12e-3, 'm', 'piston diameter; A1 = pi d^2 / 4 (Table 1)',
              high=0.2, **_POS),
    ParamSpec('rod_diameter_m', 8e-3, 'm', 'piston rod diameter; A2 = A1 - pi d_rod^2 / 4',
              high=0.2, **_POS),
    ParamSpec('supply_pressure_pa', 20e6, 'Pa', 'P_s: effective supply pressure (Table 1 '
              'prints 100 MPa, see docs/calibration.md)', high=1e9, **_POS),
    ParamSpec('tank_pressure_pa', 0.0, 'Pa', 'tank (return line) gauge pressure',
              low=0.0, high=1e7),
    # hydraulics
    ParamSpec('dead_volume_1_m3', 1.0e-6, 'm^3', 'V1 at zero lift: forward chamber and lines',
              high=1e-3, **_POS),
    ParamSpec('dead_volume_2_m3', 1.0e-6, 'm^3', 'V2 at full lift: return chamber and lines',
              high=1e-3, **_POS),
    ParamSpec('bulk_modulus_factor', 0.6, '1', 'beta_e / beta_oil: entrained air and hose '
              'compliance', high=1.0, **_POS),
    ParamSpec('leakage_coeff_40_m3_per_s_pa', 2e-14, 'm^3/(s Pa)',
              'C at 40 degC (eqs 2, 3), laminar: scales with 1/mu', low=0.0, high=1e-9),
    ParamSpec('friction_b40_n_s_per_m', 5.0, 'N s/m',
              'viscous seal friction at 40 degC, scales with mu', low=0.0, high=1e4),
    ParamSpec('cq_max', 0.7, '1', 'turbulent discharge coefficient of the orifices',
              high=1.0, **_POS),
    ParamSpec('lambda_turbulent', 12000.0, '1', 'flow number above which orifices are fully '
              'turbulent', high=1e6, **_POS),
    ParamSpec('lambda_laminar', 50.0, '1', 'flow number below which orifice flow is laminar',
              high=1e5, **_POS),
    ParamSpec('transition_exponent', 0.28, '1', 'n in Cq = cq_max (lambda/lambda_t)^n between '
              'laminar and turbulent (fitted to Figure 9)', low=0.0, high=1.0),
    ParamSpec('supply_orifice_area_m2', 1.76e-6, 'm^2', 'A0 of the servo supply edge (eq 4)',
              high=1e-3, **_POS),
    ParamSpec('tank_orifice_area_m2', 1.72e-6, 'm^2', 'A0 of the servo tank edge', high=1e-3,
              **_POS),
    ParamSpec('return_orifice_area_m2', 6e-6, 'm^2', 'orifice feeding the return chamber '
              'from the supply (eq 4, Q2)', high=1e-3, **_POS),
    # servo valve
    ParamSpec('servo_max_voltage_v', 12.0, 'V', 'command voltage of a fully open servo valve',
              high=100.0, **_POS),
    ParamSpec('servo_delay_40_s', 0.05e-3, 's', 'tau_delay: pure delay at 40 degC',
              low=0.0, high=0.05),
    ParamSpec('servo_delay_visc_exponent', 0.1, '1', 'tau_delay = tau_40 (nu/nu_40)^e',
              low=0.0, high=1.0),
    ParamSpec('servo_spool_time_constant_s', 0.3e-3, 's', 'first-order spool time constant',
              high=0.05, **_POS),
    # snubbers (section 2.1, Figure 2)
    ParamSpec('snubber_enabled', True, '', 'hydraulic snubbers fitted'),
    ParamSpec('snubber_close_length_m', 1.0e-3, 'm', 'closing snubber engages this far above '
              'the seat', high=0.01, **_POS),
    ParamSpec('snubber_close_area_m2', 1.6e-7, 'm^2', 'closing snubber orifice area at the seat',
              high=1e-3, **_POS),
    ParamSpec('snubber_close_exponent', 0.55, '1', 'area profile exponent of the closing snubber',
              high=4.0, **_POS),
    ParamSpec('snubber_open_length_m', 0.3e-3, 'm', 'opening snubber engages this far below '
              'full lift', high=0.01, **_POS),
    ParamSpec('snubber_open_area_m2', 1.5e-6, 'm^2', 'opening snubber orifice area at full lift',
              high=1e-3, **_POS),
    ParamSpec('snubber_open_exponent', 0.5, '1', 'area profile exponent of the opening snubber',
              high=4.0, **_POS),
    # stops
    ParamSpec('restitution_seat', 0.3, '1', 'coefficient of restitution at the seat',
              low=0.0, high=1.0),
    ParamSpec('restitution_top', 0.3, '1', 'coefficient of restitution at the full-lift stop',
              low=0.0, high=1.0),
    ParamSpec('stick_velocity_mps', 0.02, 'm/s', 'impacts slower than this come to rest',
              high=1.0, **_POS),
    ParamSpec('cavitation_pressure_pa', -0.09e6, 'Pa', 'lowest gauge pressure in a chamber',
              low=-0.1e6, high=0.0),
    # simplified linear model (eqs 1, 5)
    ParamSpec('linear_force_n', 260.0, 'N', 'F_supply of eq (5) in the linear model',
              high=1e6, **_POS),
    ParamSpec('linear_b40_n_s_per_m', 40.0, 'N s/m', 'b(T) of the linear model at 40 degC '
              '(Figure 9)', high=1e4, **_POS),
    ParamSpec('linear_b_visc_exponent', 0.267, '1', 'b(T) = b_40 (nu/nu_40)^e; 0.267 gives '
              '80 N s/m at -3 degC (Figure 9)', low=0.0, high=2.0),
    # numerics
    ParamSpec('substeps', 14, '1', 'internal sub-steps per sample (nonlinear model)',
              low=1, high=10000),
])

PROFILES = ('effective', 'as-printed')


@dataclass(frozen=True)
class PlantParams:
    """
    Table 1 and the nomenclature as one validated parameter set, SI units.

    ``PlantParams()`` is the calibrated effective set (docs/calibration.md);
    ``PlantParams.as_printed()`` uses Table 1 literally (100 MPa supply, linear force of the
    full supply pressure on the piston).
    """

    oil: OilModel = field(default_factory=OilModel)
    moving_mass_kg: float = PLANT_SPECS['moving_mass_kg'].default
    spring_rate_n_per_m: float = PLANT_SPECS['spring_rate_n_per_m'].default
    spring_preload_n: float = PLANT_SPECS['spring_preload_n'].default
    max_lift_m: float = PLANT_SPECS['max_lift_m'].default
    piston_diameter_m: float = PLANT_SPECS['piston_diameter_m'].default
    rod_diameter_m: float = PLANT_SPECS['rod_diameter_m'].default
    supply_pressure_pa: float = PLANT_SPECS['supply_pressure_pa'].default
    tank_pressure_pa: float = PLANT_SPECS['tank_pressure_pa'].default
    dead_volume_1_m3: float = PLANT_SPECS['dead_volume_1_m3'].default
    dead_volume_2_m3: float = PLANT_SPECS['dead_volume_2_m3'].default
    bulk_modulus_factor: float = PLANT_SPECS['bulk_modulus_factor'].default
    leakage_coeff_40_m3_per_s_pa: float = PLANT_SPECS['leakage_coeff_40_m3_per_s_pa'].default
    friction_b40_n_s_per_m: float = PLANT_SPECS['friction_b40_n_s_per_m'].default
    cq_max: float = PLANT_SPECS['cq_max'].default
    lambda_turbulent: float = PLANT_SPECS['lambda_turbulent'].default
    lambda_laminar: float = PLANT_SPECS['lambda_laminar'].default
    transition_exponent: float = PLANT_SPECS['transition_exponent'].default
    supply_orifice_area_m2: float = PLANT_SPECS['supply_orifice_area_m2'].default
    tank_orifice_area_m2: float = PLANT_SPECS['tank_orifice_area_m2'].default
    return_orifice_area_m2: float = PLANT_SPECS['return_orifice_area_m2'].default
    servo_max_voltage_v: float = PLANT_SPECS['servo_max_voltage_v'].default
    servo_delay_40_s: float = PLANT_SPECS['servo_delay_40_s'].default
    servo_delay_visc_exponent: float = PLANT_SPECS['servo_delay_visc_exponent'].default
    servo_spool_time_constant_s: float = PLANT_SPECS['servo_spool_time_constant_s'].default
    snubber_enabled: bool = PLANT_SPECS['snubber_enabled'].default
    snubber_close_length_m: float = PLANT_SPECS['snubber_close_length_m'].default
    snubber_close_area_m2: float = PLANT_SPECS['snubber_close_area_m2'].default
    snubber_close_exponent: float = PLANT_SPECS['snubber_close_exponent'].default
    snubber_open_length_m: float = PLANT_SPECS['snubber_open_length_m'].default
    snubber_open_area_m2: float = PLANT_SPECS['snubber_open_area_m2'].default
    snubber_open_exponent: float = PLANT_SPECS['snubber_open_exponent'].default
    restitution_seat: float = PLANT_SPECS['restitution_seat'].default
    restitution_top: float = PLANT_SPECS['restitution_top'].default
    stick_velocity_mps: float = PLANT_SPECS['stick_velocity_mps'].default
    cavitation_pressure_pa: float = PLANT_SPECS['cavitation_pressure_pa'].default
    linear_force_n: float = PLANT_SPECS['linear_force_n'].default
    linear_b40_n_s_per_m: float = PLANT_SPECS['linear_b40_n_s_per_m'].default
    linear_b_visc_exponent: float = PLANT_SPECS['linear_b_visc_exponent'].default
    substeps: int = PLANT_SPECS['substeps'].default

    def __post_init__(self):
        values = {f.name: getattr(self, f.name) for f in fields(self) if f.name != 'oil'}
        validate(PLANT_SPECS, values)
        if not isinstance(self.oil, OilModel):
            raise ValueError(f'parameter oil={self.oil!r}: expected an OilModel')
        if not self.rod_diameter_m < self.piston_diameter_m:
            raise ValueError(
                f'parameter rod_diameter_m={self.rod_diameter_m!r} out of range: allowed '
                f'(0, piston_diameter_m={self.piston_diameter_m!r}) m')

    @classmethod
    def as_printed(cls, **overrides) -> 'PlantParams':
        """Table 1 as printed: 100 MPa supply and F_supply = 100 MPa * A1 in the linear model."""
        a1 = math.pi / 4.0 * 12e-3 ** 2
        base = {'supply_pressure_pa': 100e6, 'linear_force_n': 100e6 * a1}
        base.update(overrides)
        return cls(**base)

    @classmethod
    def profile(cls, name: str, **overrides) -> 'PlantParams':
        """Parameter set by profile name: ``effective`` (default) or ``as-printed``."""
        if name == 'effective':
            return cls(**overrides)
        if name == 'as-printed':
            return cls.as_printed(**overrides)
        raise ValueError(f'parameter profile={name!r} not allowed: one of {", ".join(PROFILES)}')

    def with_(self, **changes) -> 'PlantParams':
        """Return a copy with some fields changed (validated again)."""
        return replace(self, **changes)

    @property
    def area_1_m2(self) -> float:
        """A1: upper (forward chamber) piston area."""
        return math.pi / 4.0 * self.piston_diameter_m ** 2

    @property
    def area_2_m2(self) -> float:
        """A2: lower (return chamber) annulus area."""
        return self.area_1_m2 - math.pi / 4.0 * self.rod_diameter_m ** 2


class PlantOutput(NamedTuple):
    """
    What the plant gives after one sample (truth, not a sensor reading).

    Event fields are nan unless the event happened during this sample; their times are exact
    (sub-sample) times in seconds on the caller's time axis. (A NamedTuple: immutable, and
    cheap to build at 1 kHz.)
    """

    time: float
    lift_m: float
    velocity_mps: float
    p1_pa: float
    p2_pa: float
    spool: float
    seated: bool
    full_open: bool
    net_hydraulic_force_n: float
    seat_time_s: float = math.nan
    landing_velocity_mps: float = math.nan
    full_lift_time_s: float = math.nan
    liftoff_time_s: float = math.nan
    bounces: int = 0
    peak_velocity_mps: float = 0.0
    min_velocity_mps: float = 0.0


@dataclass
class PlantState:
    """Explicit, copyable state of the plant (both models)."""

    y: np.ndarray  # [x, v, p1, p2, s]
    mode: int
    pending: List[Tuple[float, float]]  # servo targets (switch time, spool target) not yet due
    s_target: float
    time: float
    bounces: int
    rebound_pending: float
    last_command_v: float
    #: at rest: held on a stop, the spool at its target and the chamber pressures settled
    #: (within :data:`QUIET_PA` over the last sample); the next sample without a command edge
    #: then leaves the state as it is (nothing can move) instead of integrating it
    quiet: bool = False


class CevaPlant:
    """
    The camless engine valve actuator as a hardware stand-in: one ``update`` per sample.

    ``oil_temp_c`` may change between samples (a cold start ramp); the oil-dependent
    coefficients are recomputed when it does.
    """

    def __init__(self, params: Optional[PlantParams] = None, oil_temp_c: float = 40.0,
                 model: str = 'nonlinear'):
        if model not in ('nonlinear', 'linear'):
            raise ValueError(f'parameter model={model!r} not allowed: one of nonlinear, linear')
        self.params = params if params is not None else PlantParams()
        self.model = model
        self._temp = None
        #: run-time conditions (fault injection): supply scale, leakage scale, oil offset degC
        self._cond = (1.0, 1.0, 0.0)
        self._stuck = False
        self.oil_temp_c = oil_temp_c
        self.reset()

    # -- configuration -------------------------------------------------------------------------
    @property
    def oil_temp_c(self) -> float:
        """Oil temperature in degC (validated against the oil model's range)."""
        return self._temp

    @oil_temp_c.setter
    def oil_temp_c(self, value: float) -> None:
        t = self.params.oil.check_temperature(value)
        if t != self._temp:
            if self._cond[2] != 0.0:
                self.params.oil.check_temperature(t + self._cond[2])
            self._temp = t
            self._P = self._build_vector(t)
            self._lin = None
            self._partials = {}
            self._unsettle()

    @property
    def effective_oil_temp_c(self) -> float:
        """Oil temperature the model uses: ``oil_temp_c`` plus the run-time offset (degC)."""
        return self._temp + self._cond[2]

    @property
    def conditions(self) -> Tuple[float, float, float]:
        """Return the run-time ``(supply_scale, leakage_scale, oil_offset_c)``."""
        return self._cond

    def set_conditions(self, supply_scale: float = 1.0, leakage_scale: float = 1.0,
                       oil_offset_c: float = 0.0) -> None:
        """
        Change the hydraulic conditions at run time (fault injection); rebuilds the model.

        ``supply_scale``: the supply pressure ``P_s`` of eq (4) (and ``F_supply`` of eq 5) is
        ``scale x supply_pressure_pa``, in (0, 1.5]; ``leakage_scale``: the leakage ``C`` of
        eqs (2)-(3) is scaled, in [0, 1e6]; ``oil_offset_c``: added to ``oil_temp_c`` for the
        oil's properties (``b(T)``, viscosity, bulk modulus, servo delay), the sum within the
        oil model's range. The nominal ``(1, 1, 0)`` gives exactly the unfaulted model.
        """
        cond = (float(supply_scale), float(leakage_scale), float(oil_offset_c))
        if not 0.0 < cond[0] <= 1.5:
            raise ValueError(f'parameter supply_scale={supply_scale!r} out of range: allowed '
                             '(0, 1.5]')
        if not 0.0 <= cond[1] <= 1e6:
            raise ValueError(f'parameter leakage_scale={leakage_scale!r} out of range: allowed '
                             '[0, 1e6]')
        if not math.isfinite(cond[2]):
            raise ValueError(f'parameter oil_offset_c={oil_offset_c!r}: not finite')
        if cond == self._cond:
            return
        try:
            self.params.oil.check_temperature(self._temp + cond[2])
        except ValueError as exc:
            raise ValueError(f'parameter oil_offset_c={oil_offset_c!r}: {exc}') from None
        self._cond = cond
        self._P = self._build_vector(self._temp)
        self._unsettle()
        self._lin = None
        self._partials = {}

    @property
    def spool_stuck(self) -> bool:
        """Return True while the servo spool is stuck (fault injection)."""
        return self._stuck

    def set_spool_stuck(self, stuck: bool) -> None:
        """
        Stick the servo spool where it is now (True) or free it (False).

        Stuck: command edges are ignored and the spool stays at its present opening (eq 4's
        orifice areas frozen). Freed: the spool follows the last command again, after the
        servo's pure delay.
        """
        stuck = bool(stuck)
        if stuck == self._stuck:
            return
        st = self._state
        self._stuck = stuck
        if stuck:
            st.pending = []
            st.s_target = float(st.y[4])
        else:
            tgt = self.spool_target(st.last_command_v)
            if tgt != st.s_target:
                st.pending.append((st.time + self.servo_delay_s(), tgt))

    def damping_b(self, temp_c: Optional[float] = None) -> float:
        """b(T) of the simplified model (eq 1): b_40 (nu(T)/nu_40)^e, N s/m (Figure 9)."""
        t = self._temp + self._cond[2] if temp_c is None else temp_c
        p = self.params
        ratio = p.oil.kinematic_viscosity(t) / p.oil.kinematic_viscosity(40.0)
        return p.linear_b40_n_s_per_m * ratio ** p.linear_b_visc_exponent

    def servo_delay_s(self, temp_c: Optional[float] = None) -> float:
        """tau_delay(T): pure delay between a command edge and the spool's response."""
        t = self._temp + self._cond[2] if temp_c is None else temp_c
        p = self.params
        ratio = p.oil.kinematic_viscosity(t) / p.oil.kinematic_viscosity(40.0)
        return p.servo_delay_40_s * ratio ** p.servo_delay_visc_exponent

    def _build_vector(self, t: float) -> np.ndarray:
        p = self.params
        oil = p.oil
        supply_scale, leak_scale, offset = self._cond
        t = t + offset
        nu = oil.kinematic_viscosity(t)
        mu_ratio = oil.dynamic_viscosity(t) / oil.dynamic_viscosity(40.0)
        P = np.zeros(hy.N_PARAMS)
        P[hy.I_M] = p.moving_mass_kg
        P[hy.I_K] = p.spring_rate_n_per_m
        P[hy.I_FP] = p.spring_preload_n
        P[hy.I_XMAX] = p.max_lift_m
        P[hy.I_A1] = p.area_1_m2
        P[hy.I_A2] = p.area_2_m2
        P[hy.I_PS] = p.supply_pressure_pa * supply_scale
        P[hy.I_PT] = p.tank_pressure_pa
        P[hy.I_BETA] = oil.bulk_modulus(t) * p.bulk_modulus_factor
        P[hy.I_V10] = p.dead_volume_1_m3
        P[hy.I_V20] = p.dead_volume_2_m3
        P[hy.I_CLEAK] = p.leakage_coeff_40_m3_per_s_pa * leak_scale / mu_ratio
        P[hy.I_RHO] = oil.density(t)
        P[hy.I_NU] = nu
        P[hy.I_BF] = p.friction_b40_n_s_per_m * mu_ratio
        P[hy.I_CQMAX] = p.cq_max
        P[hy.I_LAMT] = p.lambda_turbulent
        P[hy.I_LAML] = p.lambda_laminar
        P[hy.I_NEXP] = p.transition_exponent
        P[hy.I_ASUP] = p.supply_orifice_area_m2
        P[hy.I_ATANK] = p.tank_orifice_area_m2
        P[hy.I_ARET] = p.return_orifice_area_m2
        P[hy.I_TAUSP] = p.servo_spool_time_constant_s
        P[hy.I_SNC_LEN] = p.snubber_close_length_m
        P[hy.I_SNC_AMIN] = p.snubber_close_area_m2
        P[hy.I_SNC_P] = p.snubber_close_exponent
        P[hy.I_SNO_LEN] = p.snubber_open_length_m
        P[hy.I_SNO_AMIN] = p.snubber_open_area_m2
        P[hy.I_SNO_P] = p.snubber_open_exponent
        P[hy.I_SNUB] = 1.0 if p.snubber_enabled else 0.0
        P[hy.I_ESEAT] = p.restitution_seat
        P[hy.I_ETOP] = p.restitution_top
        P[hy.I_VSTICK] = p.stick_velocity_mps
        P[hy.I_PMIN] = p.cavitation_pressure_pa
        return P

    @property
    def param_vector(self) -> np.ndarray:
        """Return the kernel's parameter vector at the current oil temperature (a copy)."""
        return self._P.copy()

    # -- state ---------------------------------------------------------------------------------
    def equilibrium_closed(self) -> np.ndarray:
        """State vector at rest on the seat, servo to tank: p1 = tank, p2 = supply."""
        p = self.params
        return np.array([0.0, 0.0, p.tank_pressure_pa, p.supply_pressure_pa, 0.0])

    def _unsettle(self) -> None:
        # the model changed (oil, conditions): the rest state is found again by integrating
        st = getattr(self, '_state', None)
        if st is not None:
            st.quiet = False

    def reset(self, time: float = 0.0) -> None:
        """Valve at rest on its seat, servo de-energised."""
        self._state = PlantState(y=self.equilibrium_closed(), mode=hy.MODE_SEAT, pending=[],
                                 s_target=0.0, time=float(time), bounces=0,
                                 rebound_pending=0.0, last_command_v=0.0)

    @property
    def state(self) -> PlantState:
        """Return a deep copy of the explicit state."""
        return copy.deepcopy(self._state)

    @state.setter
    def state(self, value: PlantState) -> None:
        self._state = copy.deepcopy(value)

    # -- stepping ------------------------------------------------------------------------------
    def spool_target(self, command_v: float) -> float:
        """Servo spool target for a command voltage, clipped to 0..1 (0-12 V)."""
        if not math.isfinite(command_v):
            return 0.0
        return min(max(command_v / self.params.servo_max_voltage_v, 0.0), 1.0)

    def update(self, time: float, period: float, command_v: float) -> PlantOutput:
        """
        Advance one sample from ``time`` to ``time + period`` with ``command_v`` held (ZOH).

        A non-finite command de-energises the servo valve (0 V). Returns the state at
        ``time + period`` and the events that happened in between.
        """
        self._take_command(time, period, command_v)
        if self.model == 'linear':
            return self._update_linear(time, period)
        return self._output(time + period, self._integrate(time, period))

    def advance(self, time: float, period: float, command_v: float) -> Tuple[list, int, list]:
        """
        :meth:`update` of the nonlinear model without building its :class:`PlantOutput`.

        Returns the state ``y`` at ``time + period`` (lift, velocity, p1, p2, spool), the
        contact mode and the events of the sample (``ev``: seat time, landing velocity, full
        lift time, ...), as lists: what the plant emulator block turns into its own output.
        """
        if self.model == 'linear':
            raise ValueError('advance() is for the nonlinear model: use update()')
        self._take_command(time, period, command_v)
        ev = self._integrate(time, period)
        st = self._state
        return st.y.tolist(), st.mode, ev.tolist()

    def _take_command(self, time: float, period: float, command_v: float) -> None:
        """Check ``period``; hold ``command_v`` from ``time`` (a command edge moves the spool)."""
        if not (period > 0.0 and math.isfinite(period)):
            raise ValueError(f'parameter period={period!r} out of range: allowed (0, inf) s')
        st = self._state
        st.time = float(time)
        if not math.isfinite(command_v):
            command_v = 0.0
        tgt = self.spool_target(command_v)
        last = st.pending[-1][1] if st.pending else st.s_target
        if tgt != last and not self._stuck:
            # a command edge: the spool follows after the pure delay tau_delay
            st.pending.append((time + self.servo_delay_s(), tgt))
        st.last_command_v = command_v

    def _integrate(self, time: float, period: float) -> np.ndarray:
        """Integrate eqs (2)-(4) over ``[time, time + period]``; return the sample's events."""
        st = self._state
        ev = _new_events()
        ev[7] = st.rebound_pending
        t = time
        t_end = time + period
        y = st.y
        mode = st.mode
        P = self._P
        if st.quiet and not (st.pending and st.pending[0][0] < t_end - 1e-13):
            # at rest (held on a stop, nothing changes): only the leakage flows on
            ev[6] = hy.supplied_flow(y, P) * period
            st.time = t_end
            return ev
        y0, s0 = y, st.s_target
        nsub = self.params.substeps
        h_nom = period / nsub
        while t < t_end - 1e-13:
            t_next = t_end
            if st.pending and st.pending[0][0] < t_end - 1e-13:
                t_next = max(st.pending[0][0], t)
            span = t_next - t
            if span > 1e-13:
                n = max(1, int(math.ceil(span / h_nom - 1e-9)))
                y, mode = hy.advance(y, mode, st.s_target, P, span, n, t, ev)
            t = t_next
            if st.pending and st.pending[0][0] <= t + 1e-13:
                st.s_target = st.pending.pop(0)[1]
        st.quiet = bool(mode != hy.MODE_FREE and mode == st.mode and st.s_target == s0 and
                        abs(y[4] - s0) <= QUIET_SPOOL and abs(y[2] - y0[2]) <= QUIET_PA and
                        abs(y[3] - y0[3]) <= QUIET_PA)
        st.y = y
        st.mode = int(mode)
        st.time = t_end
        st.rebound_pending = ev[7]
        st.bounces += int(ev[3])
        return ev

    def _output(self, t_end: float, ev: np.ndarray) -> PlantOutput:
        st = self._state
        y = st.y
        P = self._P
        return PlantOutput(
            time=t_end, lift_m=float(y[0]), velocity_mps=float(y[1]) if st.mode == 0 else 0.0,
            p1_pa=float(y[2]), p2_pa=float(y[3]), spool=float(y[4]),
            seated=bool(st.mode == hy.MODE_SEAT or y[0] <= 0.0),
            full_open=bool(st.mode == hy.MODE_TOP or y[0] >= self.params.max_lift_m),
            net_hydraulic_force_n=float(y[2] * P[hy.I_A1] - y[3] * P[hy.I_A2]),
            seat_time_s=float(ev[0]), landing_velocity_mps=float(ev[1]),
            full_lift_time_s=float(ev[2]), liftoff_time_s=float(ev[4]), bounces=int(ev[3]),
            peak_velocity_mps=float(ev[8]), min_velocity_mps=float(ev[9]))

    # -- linear model (eqs 1, 5) ---------------------------------------------------------------
    def linear_matrices(self, period: float) -> Tuple[np.ndarray, np.ndarray]:
        """
        Exact ZOH discretisation of m x'' + b x' + k x = f over one period.

        Returns (Phi, Gamma) with [x, v](k+1) = Phi [x, v](k) + Gamma f(k).
        """
        if self._lin is not None and self._lin[0] == period:
            return self._lin[1], self._lin[2]
        p = self.params
        m, k, b = p.moving_mass_kg, p.spring_rate_n_per_m, self.damping_b()
        a = np.array([[0.0, 1.0], [-k / m, -b / m]])
        # augmented matrix exponential [[A, B], [0, 0]] by scaling and squaring (Pade via
        # numpy-only series is accurate here: ||A h|| is small after scaling).
        aug = np.zeros((3, 3))
        aug[:2, :2] = a * period
        aug[1, 2] = period / m
        e = _expm(aug)
        self._lin = (period, e[:2, :2].copy(), e[:2, 2].copy())
        return self._lin[1], self._lin[2]

    def _update_linear(self, time: float, period: float) -> PlantOutput:
        st = self._state
        p = self.params
        # the spool of the linear model is the delayed command itself (eq 5 pulse force)
        t_end = time + period
        ev = _new_events()
        phi, gam = self.linear_matrices(period)
        t = time
        x = st.y[:2].copy()
        while t < t_end - 1e-13:
            t_next = t_end
            if st.pending and st.pending[0][0] < t_end - 1e-13:
                t_next = max(st.pending[0][0], t)
            span = t_next - t
            if span > 1e-13:
                u = p.linear_force_n * self._cond[0] * st.s_target
                force = u - p.spring_preload_n
                if st.mode == hy.MODE_SEAT and force <= 0.0:
                    pass  # held on the seat
                else:
                    if abs(span - period) < 1e-15:
                        ph, gm = phi, gam
                    else:
                        ph, gm = self._linear_partial(span)
                    st.mode = hy.MODE_FREE
                    x = ph @ x + gm * force
                    ev[8] = max(ev[8], x[1])
                    ev[9] = min(ev[9], x[1])
                    if x[0] <= 0.0 and x[1] <= 0.0:
                        if math.isnan(ev[0]):
                            ev[0] = t + span
                            ev[1] = abs(x[1])
                        x[:] = 0.0
                        st.mode = hy.MODE_SEAT
                    elif x[0] >= p.max_lift_m:
                        if math.isnan(ev[2]):
                            ev[2] = t + span
                            ev[5] = abs(x[1])
                        x[0] = p.max_lift_m
                        x[1] = 0.0
            t = t_next
            if st.pending and st.pending[0][0] <= t + 1e-13:
                st.s_target = st.pending.pop(0)[1]
        st.y[0], st.y[1] = x[0], x[1]
        st.y[4] = st.s_target
        st.time = t_end
        return self._output(t_end, ev)

    def _linear_partial(self, span: float) -> Tuple[np.ndarray, np.ndarray]:
        # the split spans of a step repeat (the servo delay is fixed at one temperature)
        key = (round(span, 15), self._temp, self._cond)
        hit = self._partials.get(key)
        if hit is not None:
            return hit
        saved = self._lin
        self._lin = None
        out = self.linear_matrices(span)
        self._lin = saved
        if len(self._partials) > 64:
            self._partials.clear()
        self._partials[key] = out
        return out


#: A valve held on a stop whose chamber pressures moved less than this in a sample (Pa: the
#: Newton tolerance of :mod:`ceva_ros.core.hydraulics`, below which a change is the solver's
#: own noise) and whose spool is within QUIET_SPOOL of its target is at rest
#: (:attr:`PlantState.quiet`).
QUIET_PA = 0.1
QUIET_SPOOL = 1e-12
_EVENTS_INIT = np.array([math.nan, math.nan, math.nan, 0.0, math.nan, math.nan, 0.0, 0.0,
                         0.0, 0.0])


def _new_events() -> np.ndarray:
    return _EVENTS_INIT.copy()


def _expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring with a 16-term Taylor series (numpy only)."""
    norm = np.abs(a).sum(axis=1).max()
    s = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0.5 else 0
    b = a / (2.0 ** s)
    term = np.eye(a.shape[0])
    out = term.copy()
    for i in range(1, 17):
        term = term @ b / i
        out = out + term
    for _ in range(s):
        out = out @ out
    return out
