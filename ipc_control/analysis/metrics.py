"""
Step-response metrics with explicit definitions, and the paper's specification table.

Pure numpy; no ROS. Every metric is computed from sampled signals with linear interpolation
between samples at band and level crossings.

Definitions (``docs/metrics.md`` has the full text):

- A step goes from ``start_value`` (the signal at the step's start) to ``final_value`` (the
  reference: 0 for a tilt recovery, the set-point for a cart step); ``step = final - start``.
- Rise time: time from the first crossing of 10 % of the step to the first crossing of 90 %.
  For a tilt recovery that is from ``|theta| = 0.9 |theta0|`` to ``|theta| = 0.1 |theta0|``.
- Settling time: first time after which the signal stays within
  ``max(band_fraction * |step|, band_floor)`` of the final value until the end of the record.
  A record that ends outside the band, or less than ``confirm_s`` after entering it, has not
  settled (None).
- Overshoot: the largest excursion beyond the final value in the direction of the step
  (for a tilt recovery: the peak of theta on the other side of zero), in signal units.
- Undershoot: the largest excursion from the start value against the direction of the step
  (a cart that first moves the wrong way to tilt the pendulum).
- Disturbance rejection (a push; no reference step): peak tilt ``max |theta|`` after the push,
  recovery time = settling time of theta to 0 in the band ``max(2 % peak |theta|, 1 mrad)``
  measured from the push, the cart's peak excursion ``max |x - x_ref|``. Rise time is not
  defined (nothing to rise to); the angle specification applies to the peak tilt.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace
import math
from typing import Any, ClassVar

from ipc_lmi.errors import SignalError
import numpy as np

# Settling band: +-2 % of the step size (the paper never defines it; design.md erratum 6).
BAND_FRACTION = 0.02
# Absolute floors of the band, so a tiny step does not ask for a band below the noise.
THETA_BAND_FLOOR_RAD = 1.0e-3
X_BAND_FLOOR_M = 1.0e-3
# Rise-time levels as fractions of the step.
RISE_LOW = 0.1
RISE_HIGH = 0.9
# A step smaller than this is "not excited": rise time and relative overshoot are undefined.
MIN_TILT_STEP_RAD = math.radians(0.5)
MIN_CART_STEP_M = 5.0e-3
# The band must hold for at least this long before the end of the record to count as settled.
SETTLE_CONFIRM_S = 0.5
# Final errors are averaged over this last part of a record.
FINAL_WINDOW_S = 0.5
# A push that moves theta by less than this from its value at the push is "not excited".
MIN_PUSH_TILT_RAD = MIN_TILT_STEP_RAD


@dataclass(frozen=True)
class Specification:
    """The paper's requirements (Section IV): settling < 5 s, overshoot < 10 deg, rise < 0.5 s."""

    settling_time_s: float = 5.0
    overshoot_deg: float = 10.0
    rise_time_s: float = 0.5


@dataclass(frozen=True)
class StepResponse:
    """Metrics of one sampled step response; None where a metric is undefined."""

    start_value: float
    final_value: float
    step: float
    excited: bool
    band: float
    t10: float | None
    t90: float | None
    rise_time: float | None
    settling_time: float | None
    settling_note: str
    overshoot: float
    overshoot_fraction: float | None
    peak_time: float | None
    undershoot: float


def _check_signal(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.ndim != 1 or t.shape != y.shape:
        raise SignalError(f't and y must be 1-D of equal length, got {t.shape} and {y.shape}')
    if t.size < 2:
        raise SignalError('a step response needs at least two samples')
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y))):
        raise SignalError('t and y must be finite')
    if np.any(np.diff(t) <= 0.0):
        raise SignalError('t must be strictly increasing')
    return t, y


def first_crossing(t: np.ndarray, p: np.ndarray, level: float) -> float | None:
    """Return the first time ``p`` reaches ``level`` from below (interpolated), or None."""
    above = np.flatnonzero(p >= level)
    if above.size == 0:
        return None
    i = int(above[0])
    if i == 0:
        return float(t[0])
    frac = (level - p[i - 1]) / (p[i] - p[i - 1])
    return float(t[i - 1] + frac * (t[i] - t[i - 1]))


def settling_time(t: np.ndarray, y: np.ndarray, final_value: float, band: float,
                  confirm_s: float = 0.0) -> tuple[float | None, str]:
    """
    Return the first time after which ``|y - final_value| <= band`` holds to the end.

    The crossing into the band is interpolated between the last sample outside and the next.
    Returns ``(None, reason)`` when the record ends outside the band or less than
    ``confirm_s`` after entering it.
    """
    t, y = _check_signal(t, y)
    error = np.abs(y - final_value)
    outside = np.flatnonzero(error > band)
    if outside.size and outside[-1] == error.size - 1:
        return None, 'outside the band at the end of the record'
    if outside.size == 0:
        t_settle = float(t[0])
    else:
        j = int(outside[-1])
        frac = (error[j] - band) / (error[j] - error[j + 1])
        t_settle = float(t[j] + frac * (t[j + 1] - t[j]))
    if t[-1] - t_settle < confirm_s:
        return None, f'record ends {t[-1] - t_settle:.3f} s after entering the band'
    return t_settle, 'settled'


def step_response(t: np.ndarray, y: np.ndarray, start_value: float, final_value: float, *,
                  band_fraction: float = BAND_FRACTION, band_floor: float = 0.0,
                  min_step: float = 0.0, confirm_s: float = 0.0) -> StepResponse:
    """
    Compute rise time, settling time, overshoot and undershoot of a sampled step response.

    ``t`` is measured from the step (``t[0]`` is usually 0); ``start_value`` is the signal
    at the step and ``final_value`` the reference it should reach.
    """
    t, y = _check_signal(t, y)
    step = float(final_value - start_value)
    excited = abs(step) > max(min_step, 0.0) and step != 0.0
    band = max(band_fraction * abs(step), band_floor)
    t_settle, note = settling_time(t, y, final_value, band, confirm_s)
    direction = math.copysign(1.0, step) if step != 0.0 else 1.0
    beyond = direction * (y - final_value)
    i_peak = int(np.argmax(beyond))
    overshoot = max(0.0, float(beyond[i_peak]))
    undershoot = max(0.0, float(np.max(-direction * (y - start_value))))
    t10 = t90 = rise = overshoot_fraction = None
    if excited:
        progress = (y - start_value) / step
        t10 = first_crossing(t, progress, RISE_LOW)
        t90 = first_crossing(t, progress, RISE_HIGH)
        if t10 is not None and t90 is not None:
            rise = t90 - t10
        overshoot_fraction = overshoot / abs(step)
    return StepResponse(
        start_value=float(start_value), final_value=float(final_value), step=step,
        excited=excited, band=band, t10=t10, t90=t90, rise_time=rise,
        settling_time=t_settle, settling_note=note, overshoot=overshoot,
        overshoot_fraction=overshoot_fraction,
        peak_time=float(t[i_peak]) if overshoot > 0.0 else None, undershoot=undershoot)


@dataclass(frozen=True)
class ControlEffort:
    """Peak |V| and the energy of the zero-order-held commands of a segment."""

    peak_abs_voltage_v: float | None
    control_energy_v2s: float | None
    commands: int


@dataclass(frozen=True)
class FinalErrors:
    """Mean cart and tilt errors over the last ``final_window_s`` of a record."""

    final_error_x_m: float
    final_error_theta_deg: float
    final_window_s: float


def control_effort(t: np.ndarray, voltage: np.ndarray, t_end: float) -> ControlEffort:
    """
    Return peak |V| and the control energy of zero-order-held commands.

    Each command ``V_k`` is held from ``t_k`` to ``t_{k+1}`` (the last one to ``t_end``), so
    the energy is ``sum V_k^2 (t_{k+1} - t_k)`` in V^2 s.
    """
    t = np.asarray(t, dtype=float)
    voltage = np.asarray(voltage, dtype=float)
    if t.size == 0:
        return ControlEffort(None, None, 0)
    held = np.diff(np.append(t, max(t_end, t[-1])))
    return ControlEffort(peak_abs_voltage_v=float(np.max(np.abs(voltage))),
                         control_energy_v2s=float(np.sum(voltage ** 2 * held)),
                         commands=int(t.size))


def final_errors(t: np.ndarray, x: np.ndarray, theta: np.ndarray, x_ref: float,
                 window_s: float = FINAL_WINDOW_S) -> FinalErrors:
    """Return the mean cart and tilt errors over the last ``window_s`` of a record."""
    t = np.asarray(t, dtype=float)
    last = t >= t[-1] - window_s
    return FinalErrors(
        final_error_x_m=float(np.mean(np.asarray(x)[last] - x_ref)),
        final_error_theta_deg=float(np.degrees(np.mean(np.asarray(theta)[last]))),
        final_window_s=float(window_s))


@dataclass(frozen=True)
class _Response:
    """What every kind of response has: whether it was excited and the specification's metrics."""

    KIND: ClassVar[str] = ''
    excited: bool
    rise_time_s: float | None
    t10_s: float | None
    t90_s: float | None
    settling_time_s: float | None
    settling_note: str
    # What the overshoot row judges: per kind, see its docstring.
    overshoot_deg: float
    peak_abs_theta_deg: float

    @property
    def kind(self) -> str:
        return self.KIND

    def to_dict(self) -> dict[str, Any]:
        """Return the response as the report's JSON holds it (``kind`` first)."""
        return {'kind': self.KIND, **asdict(self)}


@dataclass(frozen=True)
class TiltRecovery(_Response):
    """Recovery from an initial tilt theta0 back to upright (angles in deg, times in s)."""

    KIND: ClassVar[str] = 'tilt_recovery'
    initial_theta_deg: float
    theta_band_deg: float
    overshoot_time_s: float | None
    cart_settling_time_s: float | None
    cart_band_m: float
    peak_abs_x_m: float


@dataclass(frozen=True)
class CartStep(_Response):
    """A cart set-point step x0 -> x_ref; ``overshoot_deg`` is the largest tilt during it."""

    KIND: ClassVar[str] = 'cart_step'
    initial_x_m: float
    x_ref_m: float
    step_m: float
    x_band_m: float
    cart_overshoot_percent: float | None
    cart_undershoot_m: float


@dataclass(frozen=True)
class DisturbanceRejection(_Response):
    """The response to a push; times from the push, ``overshoot_deg`` is the peak tilt."""

    KIND: ClassVar[str] = 'disturbance'
    push_force_n: float | None
    theta_at_push_deg: float
    peak_theta_deg: float
    peak_time_s: float
    theta_band_deg: float
    peak_abs_x_m: float
    peak_x_time_s: float
    cart_band_m: float
    cart_settling_time_s: float | None
    max_theta_change_deg: float


Response = TiltRecovery | CartStep | DisturbanceRejection


def tilt_recovery(t: np.ndarray, x: np.ndarray, theta: np.ndarray,
                  x_ref: float) -> TiltRecovery:
    """
    Metrics of a recovery from an initial tilt ``theta0 = theta[0]`` back to upright.

    theta: step from theta0 to 0, band ``max(2 % |theta0|, 1 mrad)``; overshoot is the peak of
    theta on the other side of zero. The cart's return to ``x_ref`` is reported alongside
    (band ``max(2 % |x0 - x_ref|, 1 mm)``), without a specification.
    """
    tilt = step_response(t, theta, theta[0], 0.0, band_floor=THETA_BAND_FLOOR_RAD,
                         min_step=MIN_TILT_STEP_RAD, confirm_s=SETTLE_CONFIRM_S)
    cart = step_response(t, x, x[0], x_ref, band_floor=X_BAND_FLOOR_M,
                         min_step=MIN_CART_STEP_M, confirm_s=SETTLE_CONFIRM_S)
    return TiltRecovery(
        initial_theta_deg=math.degrees(float(theta[0])),
        theta_band_deg=math.degrees(tilt.band),
        excited=tilt.excited,
        rise_time_s=tilt.rise_time,
        t10_s=tilt.t10,
        t90_s=tilt.t90,
        settling_time_s=tilt.settling_time,
        settling_note=tilt.settling_note,
        overshoot_deg=math.degrees(tilt.overshoot),
        overshoot_time_s=tilt.peak_time,
        peak_abs_theta_deg=math.degrees(float(np.max(np.abs(theta)))),
        cart_settling_time_s=cart.settling_time,
        cart_band_m=cart.band,
        peak_abs_x_m=float(np.max(np.abs(np.asarray(x) - x_ref))))


def cart_step(t: np.ndarray, x: np.ndarray, theta: np.ndarray, x_ref: float) -> CartStep:
    """
    Metrics of a cart set-point step from ``x0 = x[0]`` to ``x_ref``.

    x: rise 10-90 % of ``x_ref - x0``, band ``max(2 % |x_ref - x0|, 1 mm)`` around ``x_ref``,
    overshoot beyond ``x_ref`` in % of the step. The angle specification (10 deg) applies to
    the pendulum's largest tilt ``max |theta|`` during the move.
    """
    cart = step_response(t, x, x[0], x_ref, band_floor=X_BAND_FLOOR_M,
                         min_step=MIN_CART_STEP_M, confirm_s=SETTLE_CONFIRM_S)
    overshoot_pct = (None if cart.overshoot_fraction is None
                     else 100.0 * cart.overshoot_fraction)
    peak_tilt = math.degrees(float(np.max(np.abs(theta))))
    return CartStep(
        initial_x_m=float(x[0]),
        x_ref_m=float(x_ref),
        step_m=cart.step,
        x_band_m=cart.band,
        excited=cart.excited,
        rise_time_s=cart.rise_time,
        t10_s=cart.t10,
        t90_s=cart.t90,
        settling_time_s=cart.settling_time,
        settling_note=cart.settling_note,
        cart_overshoot_percent=overshoot_pct,
        cart_undershoot_m=cart.undershoot,
        overshoot_deg=peak_tilt,
        peak_abs_theta_deg=peak_tilt)


def disturbance_rejection(t: np.ndarray, x: np.ndarray, theta: np.ndarray, x_ref: float,
                          force: float | None = None) -> DisturbanceRejection:
    """
    Metrics of the response to a push at ``t[0]`` (the state the push acts after).

    The reference is the upright ``theta = 0`` and the set-point ``x_ref``; there is no
    reference step. theta: peak tilt ``max |theta|`` (and when), recovery time = the first
    time after which ``|theta| <= max(2 % peak |theta|, 1 mrad)`` holds to the end (at least
    0.5 s), from the push. Cart: peak excursion ``max |x - x_ref|`` (and when), its return
    into ``max(2 % of that, 1 mm)`` of ``x_ref``, reported without a specification. The push
    is "not excited" when theta never moves 0.5 deg from its value at the push.
    """
    t, theta = _check_signal(t, theta)
    x = np.asarray(x, dtype=float)
    abs_theta = np.abs(theta)
    i_peak = int(np.argmax(abs_theta))
    peak = float(abs_theta[i_peak])
    moved = float(np.max(np.abs(theta - theta[0])))
    band = max(BAND_FRACTION * peak, THETA_BAND_FLOOR_RAD)
    t_settle, note = settling_time(t, theta, 0.0, band, SETTLE_CONFIRM_S)
    cart_error = np.abs(x - x_ref)
    j_peak = int(np.argmax(cart_error))
    cart_band = max(BAND_FRACTION * float(cart_error[j_peak]), X_BAND_FLOOR_M)
    cart_settle, _ = settling_time(t, x, x_ref, cart_band, SETTLE_CONFIRM_S)
    return DisturbanceRejection(
        push_force_n=None if force is None else float(force),
        theta_at_push_deg=math.degrees(float(theta[0])),
        excited=moved >= MIN_PUSH_TILT_RAD,
        peak_abs_theta_deg=math.degrees(peak),
        peak_theta_deg=math.degrees(float(theta[i_peak])),
        peak_time_s=float(t[i_peak] - t[0]),
        theta_band_deg=math.degrees(band),
        settling_time_s=None if t_settle is None else t_settle - float(t[0]),
        settling_note=note,
        overshoot_deg=math.degrees(peak),
        rise_time_s=None,
        t10_s=None,
        t90_s=None,
        peak_abs_x_m=float(cart_error[j_peak]),
        peak_x_time_s=float(t[j_peak] - t[0]),
        cart_band_m=cart_band,
        cart_settling_time_s=None if cart_settle is None else cart_settle - float(t[0]),
        max_theta_change_deg=math.degrees(moved))


def _verdict(value: float | None, limit: float, measurable: bool) -> str:
    if not measurable:
        return 'n/a'
    if value is None:
        return 'fail'
    return 'pass' if value < limit else 'fail'


@dataclass(frozen=True)
class SpecRow:
    """One row of the paper's specification table: the limit, the measured value, the result."""

    metric: str
    definition: str
    unit: str
    spec: str
    value: float | None
    result: str


def specification_table(response: Response,
                        spec: Specification = Specification()) -> list[SpecRow]:
    """
    Return the paper's specification rows for one response, each with its definition.

    Every row is 'n/a' when the response was not excited (step below the thresholds: nothing
    to judge); 'fail' when a metric is undefined for an excited response (never settled).
    A disturbance (push) has no reference step: its rows are the recovery time, the peak tilt
    (against the overshoot limit) and a rise-time row that is always 'n/a'.
    """
    excited = bool(response.excited)
    if isinstance(response, DisturbanceRejection):
        return _disturbance_table(response, spec, excited)
    if isinstance(response, TiltRecovery):
        settle_def = ('theta within max(2% |theta0|, 1 mrad) of 0 until the end '
                      f'(band {response.theta_band_deg:.3f} deg)')
        rise_def = 'theta from 0.9 theta0 to 0.1 theta0 (10-90% of the step to 0)'
        over_def = 'peak of theta on the other side of zero'
    else:
        settle_def = ('x within max(2% |x_ref - x0|, 1 mm) of x_ref until the end '
                      f'(band {1000.0 * response.x_band_m:.2f} mm)')
        rise_def = 'x from 10% to 90% of the step x0 -> x_ref'
        over_def = 'largest pendulum tilt max|theta| during the cart move'
    return [
        _row('settling time', settle_def, 's', spec.settling_time_s,
             response.settling_time_s, excited),
        _row('overshoot', over_def, 'deg', spec.overshoot_deg, response.overshoot_deg, excited),
        _row('rise time', rise_def, 's', spec.rise_time_s, response.rise_time_s, excited),
    ]


def _row(metric: str, definition: str, unit: str, limit: float, value: float | None,
         excited: bool) -> SpecRow:
    return SpecRow(metric, definition, unit, f'< {limit:g}', value,
                   _verdict(value, limit, excited))


def _disturbance_table(response: DisturbanceRejection, spec: Specification,
                       excited: bool) -> list[SpecRow]:
    settle_def = ('recovery: theta within max(2% peak |theta|, 1 mrad) of 0 until the end, '
                  f'timed from the push (band {response.theta_band_deg:.3f} deg)')
    peak_def = ('largest tilt max |theta| after the push; the overshoot limit of the paper '
                'applied to the tilt the push causes (a push has no step to overshoot)')
    rise_def = 'not defined for a push: the reference does not step, there is nothing to rise to'
    return [
        _row('settling time', settle_def, 's', spec.settling_time_s,
             response.settling_time_s, excited),
        _row('peak tilt', peak_def, 'deg', spec.overshoot_deg, response.overshoot_deg, excited),
        replace(_row('rise time', rise_def, 's', spec.rise_time_s, None, excited), result='n/a'),
    ]
