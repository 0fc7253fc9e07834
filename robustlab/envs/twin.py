"""A hardware twin of a lab cart-pole: the Quanser IP02 with its long (or short) pendulum.

The twin takes a motor voltage, not a force: a DC motor with back-EMF drives the cart through a
gearbox and a pinion, and the coupled cart-pole equations are integrated with fixed sub-steps
(RK4 or explicit Euler, 1 ms by default) inside each control step (20 ms, 50 Hz, by default).
Four imperfections of the rig can each be switched on: Coulomb friction on the cart, encoder
quantisation of position and angle (velocities then come from differences of the counts, as a
controller reading the encoders computes them), one control sample of latency on the voltage,
and the amplifier's saturation. Preset ``"real"`` switches all four on, ``"ideal"`` none.

Sources of the numbers (each field below names its own):

- [P] SimuRLacra, ``Pyrado/pyrado/environments/pysim/quanser_cartpole.py``,
  ``QCartPoleSim.get_nominal_domain_param`` and ``_step_dynamics`` (Muratore et al.);
- [R] SimuRLacra, ``Pyrado/pyrado/environments/quanser/quanser_cartpole.py``,
  ``QCartPoleReal._create_spaces``: the action bound of the real rig, 8 V ("original: 24");
- [Q] Quanser's ``config_ip02.m`` (2012, shipped in SimuRLacra's
  ``environments/quanser/servers/cartpole/``): encoder resolutions, amplifier limits.

:func:`twin_sim_params` is the twin's *sim*, the idealised model an engineer writes first
(Euler at the control step, viscous friction only, exact sensors, no latency) as a
:class:`~robustlab.envs.params.CartPoleParams`, so robustlab's env, wrappers and controllers
serve it unchanged.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any, Literal

import gymnasium as gym
import numba
import numpy as np
import numpy.typing as npt
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from robustlab import streams
from robustlab.envs.cartpole import episode_start, initial_states
from robustlab.envs.params import CartPoleParams

FloatArray = npt.NDArray[np.float64]
Pole = Literal["long", "short"]
Integrator = Literal["rk4", "euler"]

LONG_POLE = {"pole_mass": 0.23, "pole_half_length": 0.641 / 2}
"""[P] ``long=True``: pole mass 0.23 kg, full length 0.641 m (half-length 0.3205 m)."""
SHORT_POLE = {"pole_mass": 0.127, "pole_half_length": 0.3365 / 2}
"""[P] ``long=False``: pole mass 0.127 kg, full length 0.3365 m."""

_RACK_PITCH = 1e-2 / 6.01
"""[Q] ``Pr``: rack pitch, m per tooth."""
_POSITION_PINION_TEETH = 56
"""[Q] ``N_pp``: teeth of the cart's position pinion."""
_ENCODER_COUNTS = 4 * 1024
"""[Q] counts per revolution of both quadrature encoders (1024 lines, 4 counts each)."""


@dataclass(frozen=True)
class TwinParams:
    """The IP02's physical constants, SI units; defaults are the datasheet's, long pole."""

    gravity: float = 9.81
    """Gravitational acceleration, m/s² [P ``g``]."""
    cart_mass: float = 0.38
    """Cart mass without the rotor, kg [P ``m_cart``]."""
    rail_length: float = 0.814
    """Length of the rail, m [P ``l_rail``, Q ``Tc``]."""
    rail_margin: float = 0.05
    """The episode ends this far from either end of the rail, m [P ``x_buffer``]."""
    angle_limit: float = 15 * math.pi / 180
    """The episode ends when |θ| exceeds this, rad [P ``QCartPoleStabSim.stab_thold``, 15°]."""
    gear_ratio: float = 3.71
    """Planetary gearbox ratio [P ``K_g``]."""
    pinion_radius: float = 6.35e-3
    """Motor pinion radius, m [P ``r_mp``]."""
    armature_resistance: float = 2.6
    """Motor armature resistance, Ω [P ``R_m``]."""
    torque_constant: float = 7.67e-3
    """Motor torque constant, N·m/A, equal to the back-EMF constant in V·s/rad [P ``k_m``]."""
    motor_efficiency: float = 0.9
    """Motor efficiency [P ``eta_m``]."""
    gear_efficiency: float = 0.9
    """Gearbox efficiency [P ``eta_g``]."""
    rotor_inertia: float = 3.9e-7
    """Rotor inertia, kg·m² [P ``J_m``]."""
    cart_damping: float = 5.4
    """Equivalent viscous damping of the cart, N·s/m [P ``B_eq``]."""
    pole_damping: float = 0.0024
    """Viscous damping at the pivot, N·m·s/rad [P ``B_pole``]."""
    pole_mass: float = LONG_POLE["pole_mass"]
    """Pole mass, kg [P, long pole]."""
    pole_half_length: float = LONG_POLE["pole_half_length"]
    """Pivot to the pole's centre of mass, m [P ``l_pole``, long pole]."""
    voltage_max: float = 8.0
    """Voltage of action 1 and the amplifier's bound, V [R ``max_act``]."""
    current_max: float = 4.0
    """Amplifier's maximum output current, A [Q ``IMAX_AMP``, VoltPAQ]."""
    cart_encoder: float = _RACK_PITCH * _POSITION_PINION_TEETH / _ENCODER_COUNTS
    """Cart encoder resolution, m per count [Q ``K_EC`` = 22.7485 µm]."""
    pole_encoder: float = 2 * math.pi / _ENCODER_COUNTS
    """Pendulum encoder resolution, rad per count [Q ``K_EP``]."""
    coulomb_friction: float = 0.5
    """Coulomb friction force on the cart, N. Neither [P] nor [Q] documents one: 0.5 N (5% of
    the peak force at 8 V) is an assumption; replace it with your rig's measurement."""
    coulomb_velocity: float = 0.01
    """Velocity over which the Coulomb force turns from −1 to +1 of its value (``tanh``), m/s:
    the integrable stand-in for ``sign(x_dot)``."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise TypeError(f"TwinParams.{f.name}: expected a number, got {value!r}")
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"TwinParams.{f.name}: expected a finite number >= 0, got {value}")
        for name in ("cart_mass", "pole_mass", "pole_half_length", "pinion_radius"):
            if getattr(self, name) <= 0:
                raise ValueError(f"TwinParams.{name}: expected > 0, got {getattr(self, name)}")
        for name in ("armature_resistance", "coulomb_velocity", "angle_limit"):
            if getattr(self, name) <= 0:
                raise ValueError(f"TwinParams.{name}: expected > 0, got {getattr(self, name)}")
        if self.position_limit <= 0:
            raise ValueError(
                f"TwinParams.rail_margin: expected < rail_length / 2, got {self.rail_margin}"
            )

    @classmethod
    def with_pole(cls, pole: Pole = "long", **changes: float) -> TwinParams:
        """The datasheet rig with the ``"long"`` or ``"short"`` pendulum, then ``changes``."""
        if pole not in ("long", "short"):
            raise ValueError(f"pole: expected 'long' or 'short', got {pole!r}")
        return cls(**{**(LONG_POLE if pole == "long" else SHORT_POLE), **changes})

    def replace(self, **changes: float) -> TwinParams:
        """A copy with some fields changed (validated like the constructor)."""
        return dataclasses.replace(self, **changes)

    @property
    def position_limit(self) -> float:
        """|x| beyond which the episode ends, m: half the rail less the margin."""
        return self.rail_length / 2 - self.rail_margin

    @property
    def force_per_volt(self) -> float:
        """Force on the cart at rest per volt, N/V: η_g K_g η_m k_m η_m / (R_m r_mp) [P]."""
        return self._motor_gain * self.motor_efficiency

    @property
    def back_emf_damping(self) -> float:
        """Viscous damping the back-EMF adds, N·s/m: η_g K_g η_m k_m K_g k_m / (R_m r_mp²) [P]."""
        return self._motor_gain * self.gear_ratio * self.torque_constant / self.pinion_radius

    @property
    def rotor_mass(self) -> float:
        """The rotor's inertia seen at the cart, kg: η_g K_g² J_m / r_mp² [P ``J_eq``]."""
        return (
            self.gear_efficiency * self.gear_ratio**2 * self.rotor_inertia / self.pinion_radius**2
        )

    @property
    def _motor_gain(self) -> float:
        """η_g K_g η_m k_m / (R_m r_mp), N/V: [P]'s factor in front of the motor's voltage."""
        return (
            self.gear_efficiency
            * self.gear_ratio
            * self.motor_efficiency
            * self.torque_constant
            / (self.armature_resistance * self.pinion_radius)
        )


@dataclass(frozen=True)
class TwinExtras:
    """Which of the rig's imperfections the twin simulates."""

    coulomb: bool = False
    """Coulomb friction on the cart (``TwinParams.coulomb_friction``)."""
    quantisation: bool = False
    """Encoder counts for x and θ; the observed velocities are differences of the counts over
    one control step."""
    latency: bool = False
    """One control sample of latency: the voltage of action k is applied during step k + 1."""
    saturation: bool = False
    """The amplifier's bounds: voltage clipped to ±``voltage_max``, current to ±``current_max``.
    Off, the voltage is ``action · voltage_max`` unclipped and the current is unbounded."""


PRESETS: dict[str, TwinExtras] = {
    "ideal": TwinExtras(),
    "real": TwinExtras(coulomb=True, quantisation=True, latency=True, saturation=True),
}
"""Named sets of imperfections: ``"real"`` has all of them on, ``"ideal"`` none."""


def twin_sim_params(
    pole: Pole = "long", time_step: float = 0.02, twin: TwinParams | None = None
) -> CartPoleParams:
    """The twin's sim: its rig as robustlab's ideal cart-pole (force = action · ``force_max``).

    The motor law folds into the sim's fields: the force per volt times ``voltage_max`` is
    ``force_max``, the back-EMF adds to the viscous ``cart_friction``, and the rotor's inertia
    seen at the cart adds to ``cart_mass``. With extras off, the twin's force on a cart at
    velocity v is exactly ``action · force_max − (cart_friction − B_eq) v``.
    """
    p = twin if twin is not None else TwinParams.with_pole(pole)
    return CartPoleParams(
        gravity=p.gravity,
        cart_mass=p.cart_mass + p.rotor_mass,
        pole_mass=p.pole_mass,
        pole_half_length=p.pole_half_length,
        force_max=p.force_per_volt * p.voltage_max,
        time_step=time_step,
        cart_friction=p.cart_damping + p.back_emf_damping,
        pole_friction=p.pole_damping,
        position_limit=p.position_limit,
        angle_limit=p.angle_limit,
    )


# --- the physics, N plants at a time ---------------------------------------------------------


def motor_force(
    voltage: FloatArray, x_dot: FloatArray, p: TwinParams, saturation: bool
) -> FloatArray:
    """Force of the motor on the cart, N, for ``voltage`` (V) at cart velocity ``x_dot`` (m/s).

    [P]: F = η_g K_g η_m k_m / (R_m r_mp) · (η_m V − K_g k_m x_dot / r_mp), written through the
    armature current I = (η_m V − K_g k_m x_dot / r_mp) / R_m so that the amplifier's current
    bound can act on it.
    """
    current = (
        p.motor_efficiency * voltage - p.gear_ratio * p.torque_constant * x_dot / p.pinion_radius
    )
    current /= p.armature_resistance
    if saturation:
        current = np.clip(current, -p.current_max, p.current_max)
    return p._motor_gain * p.armature_resistance * current


def _constants(p: TwinParams) -> FloatArray:
    """The numbers the kernel reads, in :func:`_derivative`'s order."""
    return np.array(
        [
            p.cart_mass + p.rotor_mass,
            p.pole_mass,
            p.pole_half_length,
            p.gravity,
            p.cart_damping,
            p.pole_damping,
            p.motor_efficiency,
            p.gear_ratio * p.torque_constant / p.pinion_radius,
            p.armature_resistance,
            p.current_max,
            p._motor_gain * p.armature_resistance,
            p.coulomb_friction,
            p.coulomb_velocity,
        ]
    )


@numba.njit(cache=True, inline="always")
def _derivative(x_dot, theta, theta_dot, volts, c, coulomb, saturation):  # pragma: no cover
    """(ẍ, θ̈) of one twin: the coupled equations (θ = 0 upright, positive to the right; the
    pole a uniform rod, J = m l² / 3 about its centre [P ``J_pole``]),

        (M_eq + m) ẍ + m l cos θ θ̈ = F − B_eq ẋ − F_c(ẋ) + m l sin θ θ̇²
        m l cos θ ẍ + (J + m l²) θ̈ = m g l sin θ − B_p θ̇

    with M_eq the cart plus the rotor [P ``J_eq``] and F the motor's force
    (:func:`motor_force`), solved by Cramer's rule."""
    m_eq, m, lh, g, b_eq, b_p, eta_m, emf, r_m, i_max, gain, f_c, v_c = (
        c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10], c[11], c[12]
    )  # fmt: skip
    current = (eta_m * volts - emf * x_dot) / r_m
    if saturation:
        current = min(max(current, -i_max), i_max)
    ml = m * lh
    cos, sin = np.cos(theta), np.sin(theta)
    a11 = m_eq + m
    a12 = ml * cos
    a22 = m * lh * lh / 3.0 + m * lh * lh
    b1 = gain * current - b_eq * x_dot + ml * sin * theta_dot * theta_dot
    if coulomb:
        b1 -= f_c * np.tanh(x_dot / v_c)
    b2 = ml * g * sin - b_p * theta_dot
    det = a11 * a22 - a12 * a12
    return (b1 * a22 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det


@numba.njit(cache=True)
def _integrate(rows, volts, c, coulomb, saturation, h, substeps, rk4):  # pragma: no cover
    """``(4, N)`` rows after ``substeps`` steps of ``h`` s (RK4, or explicit Euler)."""
    out = np.empty_like(rows)
    for i in range(rows.shape[1]):
        x, xd, th, thd = rows[0, i], rows[1, i], rows[2, i], rows[3, i]
        v = volts[i]
        for _ in range(substeps):
            a1, t1 = _derivative(xd, th, thd, v, c, coulomb, saturation)
            if not rk4:
                x, xd, th, thd = x + h * xd, xd + h * a1, th + h * thd, thd + h * t1
                continue
            # stages: s2 = s + h/2 k1, s3 = s + h/2 k2, s4 = s + h k3 (positions don't enter)
            xd2, th2, thd2 = xd + 0.5 * h * a1, th + 0.5 * h * thd, thd + 0.5 * h * t1
            a2, t2 = _derivative(xd2, th2, thd2, v, c, coulomb, saturation)
            xd3, th3, thd3 = xd + 0.5 * h * a2, th + 0.5 * h * thd2, thd + 0.5 * h * t2
            a3, t3 = _derivative(xd3, th3, thd3, v, c, coulomb, saturation)
            xd4, th4, thd4 = xd + h * a3, th + h * thd3, thd + h * t3
            a4, t4 = _derivative(xd4, th4, thd4, v, c, coulomb, saturation)
            x += h / 6.0 * (xd + 2.0 * xd2 + 2.0 * xd3 + xd4)
            th += h / 6.0 * (thd + 2.0 * thd2 + 2.0 * thd3 + thd4)
            xd += h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
            thd += h / 6.0 * (t1 + 2.0 * t2 + 2.0 * t3 + t4)
        out[0, i], out[1, i], out[2, i], out[3, i] = x, xd, th, thd
    return out


def integrate(
    state: FloatArray,
    voltage: FloatArray,
    p: TwinParams,
    extras: TwinExtras,
    duration: float,
    substeps: int,
    integrator: Integrator = "rk4",
) -> FloatArray:
    """``(4, N)`` states after ``duration`` s at constant ``voltage`` (N,), V, in ``substeps``
    fixed steps of RK4 or explicit Euler (one compiled kernel for N = 1 and for a batch)."""
    rows = np.ascontiguousarray(state, dtype=np.float64)
    volts = np.ascontiguousarray(np.broadcast_to(voltage, rows.shape[1]), dtype=np.float64)
    return _integrate(
        rows,
        volts,
        _constants(p),
        extras.coulomb,
        extras.saturation,
        duration / substeps,
        int(substeps),
        integrator == "rk4",
    )


def energy(state: FloatArray, p: TwinParams) -> FloatArray:
    """Mechanical energy of ``(4, N)`` states, J (zero potential at the pivot's height)."""
    x_dot, theta, theta_dot = state[1], state[2], state[3]
    m, lh = p.pole_mass, p.pole_half_length
    cart = 0.5 * (p.cart_mass + p.rotor_mass) * x_dot**2
    pole = 0.5 * m * (x_dot**2 + 2 * x_dot * lh * theta_dot * np.cos(theta) + lh**2 * theta_dot**2)
    return cart + pole + 0.5 * (m * lh**2 / 3) * theta_dot**2 + m * p.gravity * lh * np.cos(theta)


FAILURES = np.array(["", "non_finite", "angle", "position"])
"""What each failure code means, as :data:`robustlab.envs.dynamics.FAILURE_NAMES`."""


class TwinPlant:
    """N twins and what their loop remembers (the pending voltage, the last encoder counts).

    The one implementation both envs are views of. ``state`` is ``(4, N)``, float64.
    """

    def __init__(
        self,
        num_envs: int,
        twin: TwinParams,
        extras: TwinExtras,
        time_step: float = 0.02,
        substep: float = 0.001,
        integrator: Integrator = "rk4",
    ):
        if time_step <= 0:
            raise ValueError(f"time_step: expected > 0 s, got {time_step}")
        if not 0 < substep <= time_step:
            raise ValueError(f"substep: expected in (0, time_step = {time_step}] s, got {substep}")
        if integrator not in ("rk4", "euler"):
            raise ValueError(f"integrator: expected 'rk4' or 'euler', got {integrator!r}")
        self.num_envs, self.twin, self.extras = num_envs, twin, extras
        self.time_step, self.integrator = time_step, integrator
        self.substeps = max(1, round(time_step / substep))
        self.state = np.zeros((4, num_envs))
        self.pending = np.zeros(num_envs)
        """The voltage to apply in the next step when latency is on, V."""
        self._counts = np.zeros((2, num_envs))

    def reset(self, mask: npt.NDArray[np.bool_], states: FloatArray) -> np.ndarray:
        """Start the episodes of envs ``mask`` at ``states`` ``(k, 4)``; all observations."""
        self.state[:, mask] = states.T
        self.pending[mask] = 0.0
        # The encoder counts one control step ago, as if the cart and pole had moved at their
        # initial velocities: the first difference then reads those velocities.
        before = self.state[[0, 2]][:, mask] - self.time_step * self.state[[1, 3]][:, mask]
        self._counts[:, mask] = self._quantise(before)
        return self.observe(update=mask)

    def voltage(self, actions: FloatArray) -> FloatArray:
        """Commanded voltage of actions in [-1, 1] (fractions of ``voltage_max``), V."""
        v = np.asarray(actions, dtype=np.float64).reshape(self.num_envs) * self.twin.voltage_max
        if self.extras.saturation:
            v = np.clip(v, -self.twin.voltage_max, self.twin.voltage_max)
        return v

    def step(self, actions: FloatArray) -> tuple[np.ndarray, FloatArray, np.ndarray]:
        """One control step: ``(observations (N, 4) float32, applied voltage V, failure codes)``."""
        commanded = self.voltage(actions)
        if self.extras.latency:
            applied, self.pending = self.pending, commanded
        else:
            applied = commanded
        with np.errstate(all="ignore"):
            self.state = integrate(
                self.state,
                applied,
                self.twin,
                self.extras,
                self.time_step,
                self.substeps,
                self.integrator,
            )
        codes = self.failure_codes()
        return self.observe(update=np.ones(self.num_envs, dtype=bool)), applied, codes

    def failure_codes(self) -> np.ndarray:
        """Per env: 0 inside the limits, else an index into :data:`FAILURES`."""
        s = self.state
        finite = (np.abs(s) <= np.finfo(np.float32).max).all(axis=0)
        angle = ~(np.abs(s[2]) <= self.twin.angle_limit)
        position = ~(np.abs(s[0]) <= self.twin.position_limit)
        return np.where(~finite, 1, np.where(angle, 2, np.where(position, 3, 0))).astype(np.int8)

    def observe(self, update: npt.NDArray[np.bool_]) -> np.ndarray:
        """``(N, 4)`` float32 observations; envs in ``update`` advance their encoder memory."""
        if not self.extras.quantisation:
            with np.errstate(all="ignore"):
                obs = self.state.T.astype(np.float32)
            return np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0)
        counts = self._quantise(self.state[[0, 2]])
        rates = (counts - self._counts) / self.time_step
        self._counts[:, update] = counts[:, update]
        obs = np.stack([counts[0], rates[0], counts[1], rates[1]]).T
        with np.errstate(all="ignore"):
            return np.nan_to_num(obs.astype(np.float32), nan=0.0, posinf=0.0, neginf=0.0)

    def _quantise(self, positions: FloatArray) -> FloatArray:
        """x and θ ``(2, k)`` read through the encoders, in m and rad."""
        if not self.extras.quantisation:
            return positions
        step = np.array([[self.twin.cart_encoder], [self.twin.pole_encoder]])
        with np.errstate(all="ignore"):
            return np.round(positions / step) * step


EXTRA_NAMES = tuple(f.name for f in fields(TwinExtras))
TWIN_PARAM_NAMES = tuple(f.name for f in fields(TwinParams))


def _configure(
    pole: Pole, twin: TwinParams | None, preset: str | None, overrides: dict[str, float | bool]
) -> tuple[TwinParams, TwinExtras]:
    """The twin's constants and extras from the env's keyword arguments: ``overrides`` name
    extras (switched on by any true value, so a study's float ``1.0`` works) or
    :class:`TwinParams` fields (in their units)."""
    if preset is not None and preset not in PRESETS:
        raise ValueError(f"preset: expected one of {', '.join(PRESETS)}, got {preset!r}")
    unknown = sorted(set(overrides) - set(EXTRA_NAMES) - set(TWIN_PARAM_NAMES))
    if unknown:
        raise ValueError(
            f"unknown twin extra(s) or parameter(s) {unknown}; extras: {', '.join(EXTRA_NAMES)}; "
            f"parameters: {', '.join(TWIN_PARAM_NAMES)}"
        )
    base = PRESETS[preset] if preset is not None else TwinExtras()
    extras = dataclasses.replace(
        base, **{k: bool(v) for k, v in overrides.items() if k in EXTRA_NAMES}
    )
    changes = {k: float(v) for k, v in overrides.items() if k in TWIN_PARAM_NAMES}
    params = twin if twin is not None else TwinParams.with_pole(pole)
    return (params.replace(**changes) if changes else params), extras


def _observation_space(twin: TwinParams) -> spaces.Box:
    high = np.array([twin.position_limit * 2, np.inf, twin.angle_limit * 2, np.inf], np.float32)
    return spaces.Box(-high, high, dtype=np.float32)


_ACTIONS = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)


class LabCartPoleTwinEnv(gym.Env[np.ndarray, Any]):
    """The IP02 twin as a gymnasium ``Env`` (id ``robustlab/LabCartPoleTwin-v0``).

    Args:
        pole: ``"long"`` (default) or ``"short"`` pendulum.
        preset: ``"ideal"`` (no imperfection, the default) or ``"real"`` (all of them).
        time_step: control period, s (0.02: 50 Hz).
        substep: integration step inside it, s (0.001).
        integrator: ``"rk4"`` or ``"euler"``.
        twin: the physical constants (default: the datasheet's for ``pole``).
        coulomb, quantisation, latency, saturation: switch one imperfection on or off
            (overriding the preset); any :class:`TwinParams` field (e.g. ``coulomb_friction``)
            changes that constant.

    Action: fraction of ``voltage_max`` (8 V) in [-1, 1]; observation ``[x, x_dot, θ, θ_dot]``
    (float32; m, m/s, rad, rad/s); reward +1 per step; terminated past ``position_limit``
    (0.357 m) or ``angle_limit`` (15°), with ``info["failure"]``. ``info["voltage"]`` is the
    voltage applied in the step (V) and ``info["force"]`` the motor's force at its end (N).

    Example:
        >>> import gymnasium as gym, robustlab
        >>> env = gym.make("robustlab/LabCartPoleTwin-v0", preset="real")
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, env.unwrapped.extras.latency
        ((4,), True)
    """

    metadata = {"render_modes": [], "render_fps": 50}

    def __init__(
        self,
        pole: Pole = "long",
        preset: str | None = None,
        time_step: float = 0.02,
        substep: float = 0.001,
        integrator: Integrator = "rk4",
        twin: TwinParams | None = None,
        **extras: float | bool,
    ):
        self.twin, self.extras = _configure(pole, twin, preset, extras)
        self.plant = TwinPlant(1, self.twin, self.extras, time_step, substep, integrator)
        self.metadata = {**self.metadata, "render_fps": round(1 / time_step)}
        self.action_space = _ACTIONS
        self.observation_space = _observation_space(self.twin)
        self._key: np.ndarray | None = None
        self.episode_key: np.uint64 | None = None
        self._started = False

    @property
    def state(self) -> np.ndarray | None:
        """The true float64 state ``[x, x_dot, θ, θ_dot]``, or None before reset."""
        return self.plant.state[:, 0].copy() if self._started else None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; ``options={"state": [x, x_dot, θ, θ_dot]}`` sets the state."""
        super().reset(seed=seed)
        self._key, state = episode_start(self._key, seed, self.np_random, options)
        self.episode_key = self._key[0]
        self._started = True
        obs = self.plant.reset(np.ones(1, dtype=bool), state)
        return obs[0], {"episode_key": self.episode_key}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self._started:
            raise RuntimeError("LabCartPoleTwinEnv.step called before reset")
        a = np.asarray(action, dtype=np.float64)
        if a.size != 1:
            raise ValueError(f"action: expected 1 value, got shape {a.shape}")
        obs, applied, codes = self.plant.step(a.reshape(1))
        force = motor_force(applied, self.plant.state[1], self.twin, self.extras.saturation)
        info: dict[str, Any] = {"voltage": float(applied[0]), "force": float(force[0])}
        terminated = bool(codes[0])
        if terminated:
            info["failure"] = str(FAILURES[codes[0]])
        return obs[0], 1.0, terminated, False, info


class LabCartPoleTwinVectorEnv(VectorEnv):
    """N twins stepped in one batch (gymnasium ``VectorEnv``, ``NEXT_STEP`` autoreset).

    Arguments as :class:`LabCartPoleTwinEnv`, plus ``num_envs`` and ``max_episode_steps``.
    Env ``i`` reset with ``seed=s`` follows the single env reset with ``seed=s + i``. Info keys
    (with gymnasium's ``_key`` masks): ``episode_key`` on reset, ``voltage``, ``force`` and
    ``failure`` on steps.
    """

    metadata = {"render_modes": [], "render_fps": 50, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        pole: Pole = "long",
        preset: str | None = None,
        time_step: float = 0.02,
        substep: float = 0.001,
        integrator: Integrator = "rk4",
        twin: TwinParams | None = None,
        max_episode_steps: int = 500,
        **extras: float | bool,
    ):
        if max_episode_steps < 1:
            raise ValueError(f"max_episode_steps: expected >= 1, got {max_episode_steps}")
        self.num_envs = num_envs
        self.twin, self.extras = _configure(pole, twin, preset, extras)
        self.plant = TwinPlant(num_envs, self.twin, self.extras, time_step, substep, integrator)
        self.max_episode_steps = max_episode_steps
        self.single_observation_space = _observation_space(self.twin)
        self.single_action_space = _ACTIONS
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.episode_keys = np.zeros(num_envs, dtype=np.uint64)
        self.elapsed_steps = np.zeros(num_envs, dtype=np.int64)
        self._needs_reset = np.zeros(num_envs, dtype=bool)
        self._seeded = False

    @property
    def state(self) -> np.ndarray:
        """The float64 states ``(N, 4)``."""
        return self.plant.state.T

    @property
    def dt(self) -> float:
        """One control step, s (as gymnasium's MuJoCo envs name it)."""
        return self.plant.time_step

    def reset(
        self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all envs; ``seed`` an int (env i gets seed + i) or one per env."""
        if seed is not None:
            super().reset(seed=int(np.asarray(seed).ravel()[0]))
            self.episode_keys[:] = streams.keys_from_seed(seed, self.num_envs)
        elif not self._seeded:
            super().reset(seed=None)
            start = int(self.np_random.integers(2**62))
            self.episode_keys[:] = streams.keys_from_seed(start, self.num_envs)
        else:
            self.episode_keys[:] = streams.next_keys(self.episode_keys)
        self._seeded = True
        mask = np.ones(self.num_envs, dtype=bool)
        obs = self.plant.reset(mask, initial_states(self.episode_keys))
        self.elapsed_steps[:] = 0
        self._needs_reset[:] = False
        return obs, {"episode_key": self.episode_keys.copy(), "_episode_key": mask}

    def step(self, actions: Any):
        a = np.asarray(actions, dtype=np.float64)
        if a.size != self.num_envs:
            raise ValueError(f"actions: expected {self.num_envs} values, got shape {a.shape}")
        resetting = self._needs_reset.copy()
        obs, applied, codes = self.plant.step(a.reshape(self.num_envs))
        force = motor_force(applied, self.plant.state[1], self.twin, self.extras.saturation)
        if resetting.any():
            self.episode_keys[resetting] = streams.next_keys(self.episode_keys[resetting])
            fresh = self.plant.reset(resetting, initial_states(self.episode_keys[resetting]))
            obs[resetting] = fresh[resetting]
            codes[resetting] = 0
            self.elapsed_steps[resetting] = -1
        self.elapsed_steps += 1
        stepped = ~resetting
        terminated = codes > 0
        truncated = (self.elapsed_steps >= self.max_episode_steps) & stepped
        rewards = np.where(resetting, 0.0, 1.0)
        info: dict[str, Any] = {}
        if stepped.any():
            info.update(voltage=applied, _voltage=stepped, force=force, _force=stepped.copy())
        if resetting.any():
            info.update(episode_key=self.episode_keys.copy(), _episode_key=resetting)
        if terminated.any():
            info.update(failure=FAILURES[codes], _failure=terminated.copy())
        self._needs_reset = terminated | truncated
        return obs, rewards, terminated, truncated, info
