"""
Damping identifier: model-reference gradient (MIT rule) estimator of ``b_hat`` (eqs 6-12).

The paper's Figure 8 loop in discrete time, one call per sample ``Ts``:

* Nominal model (eq 10, with the preload of eq 1 and the pulse input of eqs 5 / 13)::

      m_n x_n'' + b_hat x_n' + k_n x_n + F_pn = u_n,
      u_n = F_n          while the (delayed) servo command is on,
      u_n = -F_close_n   while it is off (F_close_n >= 0, default 0: the spring closes the valve).

  The command reaches the model input after the pure delay ``tau_n`` (the paper's
  ``tau_delay``, Figure 6), quantised to whole samples. The model lift is bounded by the seat
  (0) and the full lift ``x_max``: a model that crosses a stop is put on it at rest and stays
  there while the net force pushes into the stop, so one model represents both the opening and
  the closing stroke. At each command edge the model is re-initialised to the measured lift at
  rest with zero sensitivity, so the error ``e`` measures one free stroke.
* Sensitivity (eqs 11-12): ``S = d x_n / d b`` obeys ``m_n S'' + b S' + k_n S = -x_n'``; the
  error sensitivity is ``de/db = -S``.
* Update (eqs 6-7), normalised gradient descent of ``J = e^2 / 2`` with ``e = x_m - x_n``::

      b_hat(k+1) = b_hat(k) - alpha * e * (de/db) / (eps + (de/db)^2)
                 = b_hat(k) + alpha * e * S / (s_floor^2 + S^2),

  with the step limited to ``max_step`` and ``b_hat`` clipped to ``[b_min, b_max]``.
  Stability condition: to first order the a-priori error after the step is
  ``e (1 - alpha S^2 / (s_floor^2 + S^2))``, whose factor lies in (-1, 1) for every ``S`` iff
  ``0 < alpha < 2`` (the normalised-LMS condition for the instantaneous cost); the configuration
  enforces it, and the default ``alpha = 0.2`` (over-damped, no sign change of the error) keeps a
  margin for the model mismatch of the nonlinear plant. For the linear model ``e / S`` is the
  linearised damping error, so each adapting sample removes about ``alpha`` of it.
* Adaptation happens only while the valve moves freely: the measured lift lies in
  ``(snubber_zone, x_max - stop_margin)``, the model is not on a stop, and the sample lies within
  ``adapt_window`` after the command edge. From the command edge until the measured lift has
  passed through that band (or the window has ended) the model is not stopped at the seat or
  at full lift either (it runs on as the unbounded linear model of eq 10): a model far too fast
  (``b_hat`` far below the answer) would otherwise sit on the stop before the valve enters the
  band, its sensitivity zero, and never adapt. Then a model beyond a stop is put on it at rest.

Discretisation: the model and its sensitivity are propagated over each sample by the exact
zero-order-hold solution (closed-form 2x2 matrix exponential ``Phi(b)`` of the nominal model and
its exact derivative ``dPhi/db``, evaluated in plain floats), which equals the ZOH of the 4-state
augmented system [x, x', S, S'] for an input and ``b_hat`` held over the sample: exact to
rounding (relative ~1e-12) in free motion, for any ``Ts`` and any damping (under-, critically or
over-damped).
The only approximation is at the stops: a stop crossing is resolved at the end of the sample in
which it happens (no adaptation happens there). ``b_hat`` changes between samples, so ``S`` is the
usual MIT-rule sensitivity of the slowly-adapted model.

Timing convention: ``lift_m`` is the lift at ``time``; ``command_on`` is the servo command that
applies over ``[time, time + period)`` (then delayed by ``tau_n`` at the model input).
"""

from dataclasses import dataclass, replace
import math
from typing import NamedTuple, Optional, Tuple

from ceva_ros.core.paramspec import ParamSpec, spec_table, SpecConfig

IDENTIFIER_SPECS = spec_table([
    ParamSpec('m_n', 0.01, 'kg', 'nominal model mass m_n (eq 10), calibrated', low=0.0,
              low_exclusive=True),
    ParamSpec('k_n', 850.0, 'N/m', 'nominal model stiffness k_n (eq 10), calibrated',
              low=0.0, low_exclusive=True),
    ParamSpec('f_pn', 0.0, 'N', 'nominal model spring preload F_pn (eq 1, F), calibrated',
              low=0.0),
    ParamSpec('f_n', 47.7, 'N', 'nominal opening pulse force F_n (eqs 5, 13), calibrated',
              low=0.0, low_exclusive=True),
    ParamSpec('f_close_n', 49.1, 'N',
              'nominal closing force F_close_n, applied towards the seat while the command is off',
              low=0.0),
    ParamSpec('tau_n', 0.0, 's', 'pure delay command edge -> model input tau_n (Figure 6)',
              low=0.0, high=0.1),
    ParamSpec('x_max', 7.1e-3, 'm', 'full lift x_max (Table 1), upper stop of the model',
              low=0.0, low_exclusive=True),
    ParamSpec('snubber_zone', 2.5e-3, 'm',
              'no adaptation below this lift (the snubber and the start of a stroke)', low=0.0),
    ParamSpec('stop_margin', 1e-3, 'm',
              'no adaptation above x_max - stop_margin (the end of a stroke)', low=0.0),
    ParamSpec('adapt_window', 0.025, 's', 'adaptation allowed within this time after an edge',
              low=0.0, low_exclusive=True),
    ParamSpec('alpha', 0.2, '1', 'normalised adaptation gain alpha (eq 7), 0 < alpha < 2',
              low=0.0, high=2.0, low_exclusive=True, high_exclusive=True),
    ParamSpec('sensitivity_floor', 1e-6, 'm/(N s/m)',
              'normaliser floor s_floor of the gradient, eps = s_floor^2',
              low=0.0, low_exclusive=True),
    ParamSpec('max_step', 25.0, 'N s/m', 'largest |b_hat| change in one sample',
              low=0.0, low_exclusive=True),
    ParamSpec('b_min', 5.0, 'N s/m', 'lower bound of b_hat', low=0.0, low_exclusive=True),
    ParamSpec('b_max', 300.0, 'N s/m', 'upper bound of b_hat', low=0.0, low_exclusive=True),
    ParamSpec('b_init', 40.0, 'N s/m', 'initial b_hat', low=0.0, low_exclusive=True),
])

SEAT = -1
FREE = 0
FULL = 1
#: Build a NamedTuple from a tuple of its fields without its Python-level ``__new__`` (hot path).
_new = tuple.__new__


@dataclass(frozen=True)
class IdentifierConfig(SpecConfig):
    """
    Configuration of the damping identifier (eqs 6-12); see :data:`IDENTIFIER_SPECS`.

    ``f_n``, ``m_n``, ``k_n`` and ``tau_n`` are calibration parameters (docs/calibration.md);
    the defaults are placeholders.
    """

    SPECS = IDENTIFIER_SPECS

    m_n: float = 0.01
    k_n: float = 850.0
    f_pn: float = 0.0
    f_n: float = 47.7
    f_close_n: float = 49.1
    tau_n: float = 0.0
    x_max: float = 7.1e-3
    snubber_zone: float = 2.5e-3
    stop_margin: float = 1e-3
    adapt_window: float = 0.025
    alpha: float = 0.2
    sensitivity_floor: float = 1e-6
    max_step: float = 25.0
    b_min: float = 5.0
    b_max: float = 300.0
    b_init: float = 40.0

    def __post_init__(self):
        """Validate every field with its ParamSpec, then the relations between fields."""
        self.check_fields()
        if not self.b_min < self.b_max:
            raise ValueError(
                f'parameter b_min={self.b_min!r} must be < b_max={self.b_max!r}')
        if not self.b_min <= self.b_init <= self.b_max:
            raise ValueError(
                f'parameter b_init={self.b_init!r} out of range: allowed '
                f'[b_min, b_max] = [{self.b_min:g}, {self.b_max:g}] N s/m')
        if not self.snubber_zone < self.x_max - self.stop_margin:
            raise ValueError(
                f'parameter snubber_zone={self.snubber_zone!r} must be < x_max - stop_margin '
                f'= {self.x_max - self.stop_margin:g} m (empty free range)')


class IdentifierOutput(NamedTuple):
    """
    One sample of the identifier (a NamedTuple: immutable and cheap to build at 1 kHz).

    ``b_hat`` (eq 10, after this sample's update), ``adapting`` (eq 7 applied), ``error_m``
    ``e = x_m - x_n`` (eq 8, before the update), ``model_lift_m`` / ``model_velocity_mps`` the
    nominal output ``x_n``, ``x_n'`` at ``time``, ``sensitivity`` ``S = dx_n/db = -de/db``
    (eqs 11-12, in m per N s/m), ``model_stop`` -1 seat / 0 free / +1 full lift,
    ``command_edge`` True at the sample of a command edge (model re-initialised).
    """

    b_hat: float
    adapting: bool
    error_m: float
    model_lift_m: float
    model_velocity_mps: float
    sensitivity: float
    model_stop: int
    command_edge: bool


@dataclass
class IdentifierState:
    """
    Snapshot-able state of the identifier (all fields immutable values; ``copy.copy`` suffices).

    ``x``, ``v``: nominal model lift and velocity at the next sample; ``s``, ``ds``: sensitivity
    ``dx_n/db`` and its derivative; ``stop``: -1/0/+1; ``model_on``: command state at the model
    input (after ``tau_n``); ``pending``: command edges ``(k, on)`` not yet at the model input;
    ``prev_command``: last command seen (None before the first sample); ``edge_k``: sample index
    of the last command edge; ``n_adapt``: number of adapting samples so far; ``band``: where
    the measured lift is in the stroke since the edge (0 before the free band, 1 inside it,
    2 past it).
    """

    b_hat: float
    x: float = 0.0
    v: float = 0.0
    s: float = 0.0
    ds: float = 0.0
    stop: int = SEAT
    model_on: bool = False
    pending: Tuple[Tuple[int, bool], ...] = ()
    prev_command: Optional[bool] = None
    edge_k: Optional[int] = None
    n_adapt: int = 0
    band: int = 0


def zoh_matrices(m: float, b: float, k: float, h: float):
    """
    Exact ZOH transition ``Phi = expm(A h)`` of the nominal model and ``dPhi/db`` (eqs 10-12).

    ``A = [[0, 1], [-k/m, -b/m]]``. With ``sigma = -b/(2m)``, ``q = sigma^2 - k/m`` and
    ``N = A - sigma I`` (so ``N^2 = q I``): ``Phi = e^{sigma h} (cosh(sqrt(q) h) I +
    sinh(sqrt(q) h)/sqrt(q) N)``, continued to ``q < 0`` with cos/sin and to ``q ~ 0`` by its
    series. Returns two 4-tuples (row-major 2x2).
    """
    sig = -0.5 * b / m
    q = sig * sig - k / m
    z = q * h * h
    if abs(z) < 1e-2:
        es = math.exp(sig * h)
        ec = es * (1.0 + z * (1.0 / 2 + z * (1.0 / 24 + z * (1.0 / 720 + z / 40320))))
        esh = es * h * (1.0 + z * (1.0 / 6 + z * (1.0 / 120 + z * (1.0 / 5040 + z / 362880))))
        eg = es * h * h * h * (1.0 / 6 + z * (1.0 / 60 + z * (1.0 / 1680 + z / 90720)))
    else:
        if z > 0.0:
            w = math.sqrt(q)
            e1 = math.exp((sig + w) * h)
            e2 = math.exp((sig - w) * h)
            ec = 0.5 * (e1 + e2)
            esh = 0.5 * (e1 - e2) / w
        else:
            w = math.sqrt(-q)
            es = math.exp(sig * h)
            ec = es * math.cos(w * h)
            esh = es * math.sin(w * h) / w
        eg = (h * ec - esh) / (2.0 * q)
    km = k / m
    phi = (ec - sig * esh, esh, -km * esh, ec + sig * esh)
    dsig = -0.5 / m          # d sigma / d b
    dq = -sig / m            # d q / d b
    dec = dsig * h * ec + 0.5 * h * dq * esh
    desh = dsig * h * esh + dq * eg
    dphi = (dec - dsig * esh - sig * desh, desh, -km * desh, dec + dsig * esh + sig * desh)
    return phi, dphi


class DampingIdentifier:
    """
    MIT-rule identifier of the nominal damping ``b_hat`` (paper section 3.1, eqs 6-12, Figure 8).

    Call :meth:`update` once per sample. Pure: no clock, no ROS; same inputs, same outputs.
    """

    def __init__(self, config: Optional[IdentifierConfig] = None):
        """Build with a validated :class:`IdentifierConfig` (defaults if None)."""
        self.config = config if config is not None else IdentifierConfig()
        self._cache_key = None
        self._cache = None
        self._period = None
        self._period_config = None
        self._rest = None
        self.reset()

    def reset(self) -> None:
        """Return to the initial state: ``b_hat = b_init``, model at the seat, no edge seen."""
        self._st = IdentifierState(b_hat=self.config.b_init)

    @property
    def state(self) -> IdentifierState:
        """Return a copy of the current state; :meth:`load_state` restores it."""
        return replace(self._st)

    def load_state(self, state: IdentifierState) -> None:
        """Restore a state taken from :attr:`state`."""
        self._st = replace(state)

    @property
    def b_hat(self) -> float:
        """Return the current identified damping ``b_hat`` (N s/m)."""
        return self._st.b_hat

    def _matrices(self, b: float, h: float):
        key = (b, h)
        if key != self._cache_key:
            c = self.config
            self._cache = zoh_matrices(c.m_n, b, c.k_n, h)
            self._cache_key = key
        return self._cache

    def _init_model(self, lift: float) -> None:
        """Re-initialise the nominal model at rest at the measured lift, sensitivity zero."""
        st = self._st
        x_max = self.config.x_max
        if not math.isfinite(lift):
            lift = st.x
        if lift <= 0.0:
            st.x, st.stop = 0.0, SEAT
        elif lift >= x_max:
            st.x, st.stop = x_max, FULL
        else:
            st.x, st.stop = lift, FREE
        st.v = st.s = st.ds = 0.0

    def update(self, time: float, period: float, lift_m: float,
               command_on: bool) -> IdentifierOutput:
        """
        Advance one sample.

        ``time`` = k * Ts (s), ``period`` = Ts (s), ``lift_m`` the measured lift ``x_m`` at
        ``time`` (m; non-finite = no measurement, no adaptation), ``command_on`` the servo valve
        command state. Returns :class:`IdentifierOutput`.
        """
        c = self.config
        rest = self._rest
        if (rest is not None and rest[1] == lift_m and rest[2] is self._st
                and command_on == rest[2].prev_command and period == self._period
                and c is self._period_config):
            # the model rests on a stop and nothing changed: the same output again
            return rest[0]
        if period != self._period or c is not self._period_config:
            if not (period > 0.0 and math.isfinite(period)):
                raise ValueError(f'period={period!r} must be finite and > 0 s')
            self._period = period
            self._period_config = c
            self._n_delay = int(round(c.tau_n / period))
            self._n_window = int(round(c.adapt_window / period))
            self._band_lo, self._band_hi = c.snubber_zone, c.x_max - c.stop_margin
            self._gain = (c.alpha, c.sensitivity_floor ** 2, c.max_step, c.b_min, c.b_max)
        st = self._st
        k = round(time / period)
        command_on = bool(command_on)
        lift_m = float(lift_m)
        edge = False
        if st.prev_command is None:
            st.model_on = command_on
            self._init_model(lift_m)
        elif command_on != st.prev_command:
            edge = True
            st.edge_k = k
            st.band = 0
            st.pending = st.pending + ((k, command_on),)
            self._init_model(lift_m)
        st.prev_command = command_on
        if st.pending:
            n_delay = self._n_delay
            while st.pending and st.pending[0][0] + n_delay <= k:
                st.model_on = st.pending[0][1]
                st.pending = st.pending[1:]

        x_n, v_n, s = st.x, st.v, st.s
        finite = math.isfinite(lift_m)
        err = lift_m - x_n if finite else math.nan
        in_band = finite and self._band_lo < lift_m < self._band_hi
        since = k - st.edge_k if st.edge_k is not None else -1
        adapting = in_band and 0 < since <= self._n_window and st.stop == FREE
        if adapting:
            # eq 7 with de/db = -S: b <- b - alpha e (de/db) / (eps + (de/db)^2)
            alpha, eps, max_step, b_min, b_max = self._gain
            step = alpha * err * s / (eps + s * s)
            step = -max_step if step < -max_step else (max_step if step > max_step else step)
            b = st.b_hat + step
            st.b_hat = b_min if b < b_min else (b_max if b > b_max else b)
            st.n_adapt += 1
        out = _new(IdentifierOutput, (st.b_hat, adapting, err, x_n, v_n, s, st.stop, edge))
        band = st.band
        if band == 0:
            if in_band:
                st.band = band = 1
        elif band == 1 and not in_band:
            st.band = band = 2
        unbounded = 0 <= since < self._n_window and band < 2
        held = not self._propagate(period, unbounded)
        self._rest = (out, lift_m, st) if (held and not edge and not adapting and finite
                                           and not st.pending) else None
        return out

    def _propagate(self, h: float, unbounded: bool = False) -> bool:
        """
        Advance the nominal model and its sensitivity by one exact ZOH step of length h.

        ``unbounded``: the measured valve is inside the free band, so the model is not stopped
        at the seat or at full lift in this step (see the module docstring).
        Return False when the model is held on a stop (nothing changed), True otherwise.
        """
        c = self.config
        st = self._st
        u = c.f_n if st.model_on else -c.f_close_n
        net = u - c.f_pn
        if st.stop == SEAT and net <= 0.0:
            return False
        if st.stop == FULL and net - c.k_n * c.x_max >= 0.0:
            return False
        if st.stop == FREE and not unbounded and not 0.0 < st.x < c.x_max:
            # the valve has left the free band: a model that ran on beyond a stop is put on it
            if st.x <= 0.0:
                st.x, st.v, st.s, st.ds, st.stop = 0.0, 0.0, 0.0, 0.0, SEAT
            else:
                st.x, st.v, st.s, st.ds, st.stop = c.x_max, 0.0, 0.0, 0.0, FULL
            return True
        (p0, p1, p2, p3), (d0, d1, d2, d3) = self._matrices(st.b_hat, h)
        x = st.x
        dx = x - net / c.k_n          # deviation from the equilibrium (u - F_pn) / k_n
        v, s, ds = st.v, st.s, st.ds
        x1 = x - dx + p0 * dx + p1 * v
        v1 = p2 * dx + p3 * v
        s1 = p0 * s + p1 * ds + d0 * dx + d1 * v
        ds1 = p2 * s + p3 * ds + d2 * dx + d3 * v
        if unbounded:
            st.x, st.v, st.s, st.ds, st.stop = x1, v1, s1, ds1, FREE
        elif x1 <= 0.0:
            st.x, st.v, st.s, st.ds, st.stop = 0.0, 0.0, 0.0, 0.0, SEAT
        elif x1 >= c.x_max:
            st.x, st.v, st.s, st.ds, st.stop = c.x_max, 0.0, 0.0, 0.0, FULL
        else:
            st.x, st.v, st.s, st.ds, st.stop = x1, v1, s1, ds1, FREE
        return True


class NominalResponse(NamedTuple):
    """
    Lift of the nominal model (eq 10) under a command sequence, with its stop arrivals.

    ``lift_m[i]`` is the lift at ``i * period`` (``len(command_on) + 1`` values, from rest on the
    seat); ``full_lift_times_s`` / ``seat_times_s`` the times at which the model reached full
    lift / the seat (linear interpolation inside the crossing step).
    """

    lift_m: Tuple[float, ...]
    full_lift_times_s: Tuple[float, ...]
    seat_times_s: Tuple[float, ...]


def nominal_response(config: IdentifierConfig, b_hat: float, command_on, period: float
                     ) -> NominalResponse:
    """
    Run the identifier's nominal model (eqs 1, 5, 10) with a fixed damping ``b_hat``.

    ``m_n x'' + b_hat x' + k_n x + F_pn = u_n`` with ``u_n = F_n`` while the command (delayed by
    ``tau_n``, in whole steps of ``period``) is on and ``-F_close_n`` while it is off, from rest
    on the seat, bounded by the seat and ``x_max`` exactly as :class:`DampingIdentifier`
    propagates it (exact ZOH step per ``period``, put on a stop at rest when it crosses one, held
    there while the net force pushes into it). ``command_on[i]`` is the command over
    ``[i period, (i + 1) period)``. This is the simplified linear model of Figure 7 in the
    parameterisation the identifier fits (docs/results.md).
    """
    c = config
    phi, _ = zoh_matrices(c.m_n, b_hat, c.k_n, period)
    n_delay = int(round(c.tau_n / period))
    cmds = [bool(v) for v in command_on]
    x = v = 0.0
    stop = SEAT
    lifts = [0.0]
    tops, seats = [], []
    for i in range(len(cmds)):
        j = i - n_delay
        on = cmds[j] if j >= 0 else False
        net = (c.f_n if on else -c.f_close_n) - c.f_pn
        if (stop == SEAT and net <= 0.0) or (stop == FULL and net - c.k_n * c.x_max >= 0.0):
            lifts.append(x)
            continue
        dx = x - net / c.k_n
        x1 = x - dx + phi[0] * dx + phi[1] * v
        v1 = phi[2] * dx + phi[3] * v
        t = i * period
        if x1 <= 0.0:
            seats.append(t + period * x / (x - x1) if x > 0.0 else t)
            x, v, stop = 0.0, 0.0, SEAT
        elif x1 >= c.x_max:
            tops.append(t + period * (c.x_max - x) / (x1 - x) if x1 > x else t)
            x, v, stop = c.x_max, 0.0, FULL
        else:
            x, v, stop = x1, v1, FREE
        lifts.append(x)
    return NominalResponse(tuple(lifts), tuple(tops), tuple(seats))
