"""``EnvConfig``: every setting of an environment, validated in one place, grouped by concern.

Groups (each a frozen, validated dataclass)
    ``system``       the physical system: n, payload box and mass, quads, links, layout
    ``timing``       control rate, physics substeps, episode length
    ``actuation``    thrust and moment limits, the action abstraction (``action_mode``)
    ``reset``        the reset perturbation ranges (uniform, seeded)
    ``termination``  the bounds that end an episode
    ``reward``       the task's reward weights (``RewardConfig`` for the hover family)
    ``options``      the task's own options (``TaskOptions`` subclasses; ``target`` for all)
    ``realism``      sim-to-real models, all off by default (``RealismConfig``;
                     ``preset="realistic"``, see ``docs/realism.md``)

plus ``task``, the registered task name (``slung_env.task_names()``). Each task has a
``default_config()``; ``EnvConfig.make(task="name", **fields)`` starts from it.

The keyword form is flat: any field of any group by its name, e.g.
``parallel_env(n=3, payload_mass=2.0, w_position=4.0, target=(0, 0, -1))``; field names are
unique across the groups. Reading is flat too (``config.n`` is ``config.system.n``).

Units: SI (m, s, kg, N, N m); angles in DEGREES in this config (``*_deg`` fields) for
readability, converted once. The inertial frame has e3 DOWN (see ``slung_env.physics.dynamics``).
Validation is cheap and runs no physics: whatever needs the dynamics (the hover thrusts,
the spacing of the quads at hover) is computed on first use and checked when a task is
built (``EnvConfig.check()``). Errors name the field as ``EnvConfig.<field>``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .params import (DEFAULT_CABLE_DAMPING, DEFAULT_CABLE_STIFFNESS, LINK_MODELS, PAPER_DIMS,
                     QuadParams, SystemParams)
from .registry import task_class

def _require(cond: bool, name: str, rule: str, value) -> None:
    if not cond:
        raise ValueError(f"EnvConfig.{name} must be {rule}, got {value!r}")


def _finite(x) -> bool:
    try:
        return bool(np.all(np.isfinite(np.asarray(x, dtype=np.float64))))
    except (TypeError, ValueError):
        return False


def _scalar(group, names, rule: str, ok) -> None:
    for name in names:
        v = getattr(group, name)
        _require(_finite(v) and np.ndim(v) == 0 and ok(float(v)), name, rule, v)


def _integer(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def _vector(group, name: str) -> tuple:
    """Store a flat tuple of floats for ``name`` (validated by the caller)."""
    try:
        value = tuple(float(x) for x in np.ravel(getattr(group, name)))
    except (TypeError, ValueError):
        value = getattr(group, name)
    object.__setattr__(group, name, value)
    return value


# ---------------------------------------------------------------------------- the groups
@dataclass(frozen=True)
class SystemConfig:
    """n quads; payload box ``dims`` (x, y, z; m) and ``payload_mass`` (kg); identical quads
    of ``quad_mass`` (kg) and diagonal ``quad_inertia`` (kg m^2); ``link_length`` (m);
    ``layout`` (``slung_env.design.layouts.LAYOUTS``). ``params`` (a ``SystemParams``)
    overrides all of these (any layout, unequal masses); its n must equal ``n``.
    ``hover_link_tilt_deg`` in [0, 90): the hover the tasks start from (and perturb
    around) has its links tilted that far outward (``docs/tilted_links.md``; 0: vertical
    links, the original hover). It widens the quads' polygon, so a layout too tight for
    vertical links can pass ``EnvConfig.check()``; the hover shares follow it.
    ``link_model``: ``"rigid"`` (massless rigid links, the default) or ``"cable"``
    (tension-only cables of rest length ``link_length``, stiffness ``cable_stiffness``
    N/m and damping ``cable_damping`` N s/m; ``docs/cables.md``). With ``params``, its own
    link model and cable constants rule (``link_model`` follows it)."""

    n: int = 3
    dims: tuple = PAPER_DIMS
    payload_mass: float = 1.5
    quad_mass: float = 0.755
    quad_inertia: tuple = (0.0820, 0.0845, 0.1377)
    link_length: float = 1.0
    layout: str = "paper"
    params: Optional[SystemParams] = None
    hover_link_tilt_deg: float = 0.0
    link_model: str = "rigid"
    cable_stiffness: float = DEFAULT_CABLE_STIFFNESS
    cable_damping: float = DEFAULT_CABLE_DAMPING

    def __post_init__(self):
        n = self.n
        _require(_integer(n) and 1 <= n <= 64, "n", "an integer in [1, 64]", n)
        object.__setattr__(self, "n", int(n))
        dims = _vector(self, "dims")
        _require(len(dims) == 3 and _finite(dims) and min(dims) > 0, "dims",
                 "three finite sizes > 0 (m)", dims)
        J = _vector(self, "quad_inertia")
        _require(len(J) == 3 and _finite(J) and min(J) > 0, "quad_inertia",
                 "three finite principal inertias > 0 (kg m^2)", J)
        _scalar(self, ("payload_mass", "quad_mass", "link_length"), "a finite number > 0",
                lambda v: v > 0)
        _scalar(self, ("hover_link_tilt_deg",), "in [0, 90) degrees", lambda v: 0 <= v < 90)
        from .design.layouts import LAYOUTS

        _require(self.layout in LAYOUTS, "layout", f"one of {LAYOUTS}", self.layout)
        _require(self.link_model in LINK_MODELS, "link_model", f"one of {LINK_MODELS}",
                 self.link_model)
        _scalar(self, ("cable_stiffness",), "a finite stiffness > 0 (N/m)", lambda v: v > 0)
        _scalar(self, ("cable_damping",), "a finite damping >= 0 (N s/m)", lambda v: v >= 0)
        if self.params is not None:
            _require(isinstance(self.params, SystemParams), "params", "a SystemParams or None",
                     self.params)
            _require(self.params.n == n, "params", f"a SystemParams with n = {n} (EnvConfig.n)",
                     f"n = {self.params.n}")
            model = self.params.link_model
            _require(self.link_model in ("rigid", model), "link_model",
                     f"{model!r}, the link model of the given params", self.link_model)
            object.__setattr__(self, "link_model", model)

    @property
    def system_params(self) -> SystemParams:
        """``params`` if given, else the layout built from the fields (geometry only;
        built once)."""
        if self.params is not None:
            return self.params
        cached = self.__dict__.get("_system_params")
        if cached is None:
            cached = self._build_params()
            object.__setattr__(self, "_system_params", cached)
        return cached

    @property
    def link_tilt(self) -> float:
        """``hover_link_tilt_deg`` in radians (0.0 exactly for vertical links)."""
        return math.radians(float(self.hover_link_tilt_deg))

    def _build_params(self) -> SystemParams:
        try:
            p = SystemParams.from_layout(
                self.n, self.dims, self.payload_mass,
                QuadParams(self.quad_mass, np.diag(self.quad_inertia)), self.link_length,
                self.layout)
            if self.link_model == "rigid":
                return p
            return p.replace(link_model=self.link_model,
                             cable_stiffness=float(self.cable_stiffness),
                             cable_damping=float(self.cable_damping))
        except ValueError as exc:
            raise ValueError(f"EnvConfig: {exc}") from exc


@dataclass(frozen=True)
class TimingConfig:
    """``control_hz`` (actions per second), ``substeps`` (RK4 steps per action; physics
    dt = 1 / (control_hz substeps)), ``episode_seconds`` (time limit -> truncated; a whole
    number of control periods)."""

    control_hz: float = 25.0
    substeps: int = 8
    episode_seconds: float = 10.0

    def __post_init__(self):
        _scalar(self, ("control_hz", "episode_seconds"), "a finite number > 0", lambda v: v > 0)
        _require(_integer(self.substeps) and 1 <= self.substeps <= 1000, "substeps",
                 "an integer in [1, 1000]", self.substeps)
        steps = self.episode_seconds * self.control_hz
        _require(abs(steps - round(steps)) < 1e-9 * max(1.0, steps) and round(steps) >= 1,
                 "episode_seconds", "a whole number (>= 1) of control periods (1/control_hz)",
                 self.episode_seconds)


@dataclass(frozen=True)
class ActuationConfig:
    """``max_thrust`` (N, per quad capability; default ``thrust_ratio`` x the largest hover
    share), ``arm_length`` (m), ``yaw_coefficient`` (m, yaw torque per newton of thrust),
    ``max_moment`` (N m per body axis; default from arm_length, see
    ``EnvConfig.moment_limits``), ``action_mode`` (the action map,
    ``slung_env.actions.action_map_names()``)."""

    thrust_ratio: float = 2.0
    max_thrust: Optional[float] = None
    arm_length: float = 0.1
    yaw_coefficient: float = 0.0135
    max_moment: Optional[tuple] = None
    action_mode: str = "normalized"

    def __post_init__(self):
        _scalar(self, ("thrust_ratio", "arm_length"), "a finite number > 0", lambda v: v > 0)
        _scalar(self, ("yaw_coefficient",), "a finite number >= 0", lambda v: v >= 0)
        _require(self.thrust_ratio > 1.0, "thrust_ratio", "> 1 (capability above the hover share)",
                 self.thrust_ratio)
        if self.max_thrust is not None:
            _require(_finite(self.max_thrust) and np.ndim(self.max_thrust) == 0
                     and float(self.max_thrust) > 0, "max_thrust", "a finite thrust > 0 (N)",
                     self.max_thrust)
        if self.max_moment is not None:
            mm = np.asarray(self.max_moment, dtype=np.float64).ravel()
            _require(mm.shape == (3,) and _finite(mm) and np.all(mm > 0), "max_moment",
                     "three finite moments > 0 (N m)", self.max_moment)
            object.__setattr__(self, "max_moment", tuple(float(x) for x in mm))
        from .actions import action_map_names

        _require(self.action_mode in action_map_names(), "action_mode",
                 f"one of {action_map_names()}", self.action_mode)


@dataclass(frozen=True)
class ResetConfig:
    """Ranges of the uniform, seeded reset perturbations around the hover at the target:
    ``payload_offset`` (m per axis), ``payload_velocity`` (m/s per axis),
    ``payload_tilt_deg``, ``payload_rate`` (rad/s per axis), ``link_tilt_deg``,
    ``link_rate`` (rad/s per axis, kept perpendicular to the link), ``quad_tilt_deg``,
    ``quad_rate`` (rad/s per axis). ``scaled(s)`` multiplies every range by s (curricula:
    ``Task.set_reset_ranges``)."""

    payload_offset: float = 0.3
    payload_velocity: float = 0.1
    payload_tilt_deg: float = 0.0
    payload_rate: float = 0.1
    link_tilt_deg: float = 10.0
    link_rate: float = 0.1
    quad_tilt_deg: float = 5.0
    quad_rate: float = 0.1

    def __post_init__(self):
        names = [f.name for f in dataclasses.fields(self)]
        _scalar(self, names, "a finite number >= 0", lambda v: v >= 0)
        for name in ("payload_tilt_deg", "link_tilt_deg", "quad_tilt_deg"):
            _require(getattr(self, name) < 90.0, name, "in [0, 90) degrees", getattr(self, name))

    def scaled(self, scale: float) -> "ResetConfig":
        """Every range multiplied by ``scale`` (>= 0)."""
        _require(_finite(scale) and float(scale) >= 0, "reset scale", "a finite number >= 0", scale)
        return ResetConfig(**{f.name: getattr(self, f.name) * float(scale)
                              for f in dataclasses.fields(self)})


@dataclass(frozen=True)
class TerminationConfig:
    """``max_position_error`` (m), ``max_payload_tilt_deg``, ``max_quad_tilt_deg``,
    ``quad_radius`` (m, rotor-tip radius), ``min_quad_distance`` (m; default 2 quad_radius:
    rotor discs touch), ``terminate_on_slack`` and ``min_tension`` (N; a cable cannot push)."""

    max_position_error: float = 2.0
    max_payload_tilt_deg: float = 60.0
    max_quad_tilt_deg: float = 80.0
    quad_radius: float = 0.125
    min_quad_distance: Optional[float] = None
    terminate_on_slack: bool = True
    min_tension: float = 0.0

    def __post_init__(self):
        _scalar(self, ("max_position_error", "quad_radius"), "a finite number > 0",
                lambda v: v > 0)
        _scalar(self, ("max_payload_tilt_deg", "max_quad_tilt_deg"), "in (0, 180] degrees",
                lambda v: 0 < v <= 180.0)
        _require(_finite(self.min_tension) and np.ndim(self.min_tension) == 0, "min_tension",
                 "a finite number (N)", self.min_tension)
        if self.min_quad_distance is not None:
            v = self.min_quad_distance
            _require(_finite(v) and np.ndim(v) == 0 and float(v) >= 0, "min_quad_distance",
                     "a finite distance >= 0 (m)", v)

    @property
    def collision_distance(self) -> float:
        if self.min_quad_distance is not None:
            return float(self.min_quad_distance)
        return 2.0 * float(self.quad_radius)


@dataclass(frozen=True)
class RewardConfig:
    """The hover family's reward (``slung_env.tasks.hover``): weights (>= 0) of the cost
    terms, the precision bonus (``w_precision`` in position, ``w_precision_tilt`` in payload
    tilt) and its widths ``precision_sigma`` (m, > 0) and ``precision_tilt_deg`` (degrees).
    ``r = (exp(-sum of the weighted cost terms) + bonus) / (1 + w_precision +
    w_precision_tilt)``, in (0, 1] (the table in
    ``slung_env.tasks.hover``).

    The defaults are the weights the shipped policies train on (reasons in
    ``docs/training.md``, "The reward"): position, attitude and velocity costs strong enough
    that the success bands pay, the position bonus for the last centimetres, quad yaw held
    by ``w_heading`` and damped by ``w_quad_rate``. The tilt bonus is off by default.
    """

    w_position: float = 8.0
    w_attitude: float = 5.0
    w_velocity: float = 0.5
    w_payload_rate: float = 0.1
    w_link_tilt: float = 1.0
    w_link_rate: float = 0.05
    w_quad_tilt: float = 0.5
    w_quad_rate: float = 0.1
    w_thrust: float = 0.05
    w_moment: float = 0.02
    w_heading: float = 5.0
    w_precision: float = 0.5
    w_precision_tilt: float = 0.0
    precision_sigma: float = 0.1
    precision_tilt_deg: float = 5.0

    def __post_init__(self):
        _scalar(self, [f.name for f in dataclasses.fields(self) if f.name.startswith("w_")],
                "a finite number >= 0", lambda v: v >= 0)
        _scalar(self, ["precision_sigma"], "a finite number > 0 (m)", lambda v: v > 0)
        _scalar(self, ["precision_tilt_deg"], "an angle in (0, 90] (degrees)",
                lambda v: 0 < v <= 90)

    def weights(self) -> np.ndarray:
        """The fields in order (float64): the kernels' weight vector (the two widths
        last)."""
        return np.array([getattr(self, f.name) for f in dataclasses.fields(self)], dtype=np.float64)


#: The most neighbour slots an observation may have (``TaskOptions.neighbors``).
MAX_NEIGHBORS = 32


@dataclass(frozen=True)
class TaskOptions:
    """Options every task has. A task with options of its own subclasses this (field names
    unique across groups).

    ``target``                  (m, inertial) the payload's nominal hover point
    ``position_integral``       append the integral of the observed payload position error
                                to every observation and the global state (off by default;
                                ``slung_env.tasks.base``, "position integral"): the memory a
                                feed-forward policy needs to cancel a steady disturbance
    ``position_integral_limit`` (m s) its anti-windup bound per axis, > 0
    ``neighbors``               None (default: each quad sees every other quad, ``43 + 6 (n
                                - 1)`` numbers) or K in [0, ``MAX_NEIGHBORS``]: an observation
                                of one size for every n (``slung_env.fields``, "neighbors"),
                                the K nearest other attached quads with a mask, and the
                                payload's mass and box and the team size; one policy then
                                flies any team size
    """

    target: tuple = (0.0, 0.0, 0.0)
    position_integral: bool = False
    position_integral_limit: float = 1.0
    neighbors: Optional[int] = None

    def __post_init__(self):
        t = _vector(self, "target")
        _require(len(t) == 3 and _finite(t), "target", "3 finite numbers (m)", t)
        _require(isinstance(self.position_integral, (bool, np.bool_)), "position_integral",
                 "True or False", self.position_integral)
        _scalar(self, ["position_integral_limit"], "a finite number in (0, 100] (m s)",
                lambda v: 0 < v <= 100)
        k = self.neighbors
        _require(k is None or (isinstance(k, (int, np.integer)) and not isinstance(k, bool)
                               and 0 <= k <= MAX_NEIGHBORS),
                 "neighbors", f"None or an integer in [0, {MAX_NEIGHBORS}]", k)


# ---------------------------------------------------------------------------- realism
#: Named realism presets: ``preset="realistic"`` (any constructor, ``EnvConfig``) starts the
#: ``realism`` group from these values (documented as a table in ``docs/realism.md``).
REALISM_PRESETS = {
    "none": {},
    "realistic": dict(
        wind_mean=(3.0, 0.0, 0.0), wind_direction_random=True,
        turbulence_sigma=(0.3, 0.3, 0.15), turbulence_length=(36.0, 36.0, 5.0),
        payload_drag=1.05, rotor_drag=0.2, push_rate=0.05, push_impulse=0.2,
        payload_mass_range=0.2, payload_inertia_range=0.2, com_offset_range=0.02,
        link_length_range=0.1, quad_mass_range=0.1, thrust_coeff_range=0.05,
        motor_tau=0.025, motor_tau_range=0.2,
        noise_position=0.001, noise_velocity=0.01, noise_attitude=0.005, noise_rate=0.01,
        noise_link=0.005, noise_link_rate=0.01,
        bias_position=0.002, bias_attitude=0.005, bias_rate=0.005, bias_link=0.005,
        obs_latency=1, action_latency=1),
}

#: The timing a preset was characterised at, which a config built with ``preset=...`` starts
#: from (``control_hz`` / ``substeps`` given beside it still rule; ``replace(preset=...)``
#: keeps the config's own timing, the one its policy was trained at). ``realistic``: its
#: latencies are one control step each, 10 ms at 100 Hz as on the hardware it models; at
#: the default 25 Hz they would be 40 ms each.
PRESET_TIMING = {"realistic": {"control_hz": 100.0, "substeps": 2}}


@dataclass(frozen=True)
class RealismConfig:
    """Sim-to-real options every task can switch on (``slung_env.realism``); all OFF by
    default (then the task runs exactly as without them). ``preset`` names the
    ``REALISM_PRESETS`` entry the group started from (a record; the fields rule).

    Wind and drag (``slung_env.realism.disturbances``): ``wind_mean`` (m/s, inertial; rotated about
    e3 by a uniform angle per system and episode if ``wind_direction_random``), Dryden
    turbulence ``turbulence_sigma`` (u, v, w intensities, m/s) and ``turbulence_length``
    (L_u, L_v, L_w, m), ``turbulence_airspeed`` (m/s; 0: |wind_mean|, at least 1 m/s);
    ``payload_drag`` (box drag coefficient C_d, faces from ``dims``), ``air_density``
    (kg/m^3), ``rotor_drag`` (kg/s per quad, linear, in the rotor plane); pushes on the
    payload at ``push_rate`` (Hz, Poisson) of ``push_impulse`` (N s, random direction).
    Wind acts only through the drag models.

    Randomisation at reset (``slung_env.realism.randomization``; uniform, relative half-widths
    unless noted): ``payload_mass_range``, ``payload_inertia_range``, ``com_offset_range``
    (m per axis, shifts every rho), ``link_length_range``, ``quad_mass_range``,
    ``thrust_coeff_range`` (per quad: applied = (1 + d) x commanded), ``motor_tau_range``.

    Sensors (``slung_env.realism.sensors``): Gaussian noise std per group ``noise_position`` (m),
    ``noise_velocity`` (m/s), ``noise_attitude`` (rad), ``noise_rate`` (rad/s, payload and
    quad body rates), ``noise_link`` (rad), ``noise_link_rate`` (rad/s); per-episode
    constant biases ``bias_*`` (std, same groups); ``obs_latency`` (control steps).

    Actuators (``slung_env.realism.actuators``): ``motor_tau`` (s, first-order lag of every input at
    the physics rate; 0 = off), ``action_latency`` (control steps).

    CTBR (``action_mode="ctbr"``): ``rate_gain`` (1/s per body axis) and ``max_body_rate``
    (rad/s per axis, the command range). CTATT (``action_mode="ctatt"``, over the CTBR
    rate loop): ``attitude_gain`` (1/s per body axis) and ``max_tilt`` (rad, per tilt axis
    of the command, in (0, 1.2]). ``realism_force``: run the realism pipeline even
    with every model off (a test of its identity with the plain task).
    """

    preset: str = "none"
    wind_mean: tuple = (0.0, 0.0, 0.0)
    wind_direction_random: bool = False
    turbulence_sigma: tuple = (0.0, 0.0, 0.0)
    turbulence_length: tuple = (36.0, 36.0, 5.0)
    turbulence_airspeed: float = 0.0
    payload_drag: float = 0.0
    air_density: float = 1.225
    rotor_drag: float = 0.0
    push_rate: float = 0.0
    push_impulse: float = 0.0
    payload_mass_range: float = 0.0
    payload_inertia_range: float = 0.0
    com_offset_range: float = 0.0
    link_length_range: float = 0.0
    quad_mass_range: float = 0.0
    thrust_coeff_range: float = 0.0
    motor_tau_range: float = 0.0
    noise_position: float = 0.0
    noise_velocity: float = 0.0
    noise_attitude: float = 0.0
    noise_rate: float = 0.0
    noise_link: float = 0.0
    noise_link_rate: float = 0.0
    bias_position: float = 0.0
    bias_velocity: float = 0.0
    bias_attitude: float = 0.0
    bias_rate: float = 0.0
    bias_link: float = 0.0
    bias_link_rate: float = 0.0
    obs_latency: int = 0
    motor_tau: float = 0.0
    action_latency: int = 0
    rate_gain: tuple = (40.0, 40.0, 20.0)
    max_body_rate: tuple = (6.0, 6.0, 3.0)
    attitude_gain: tuple = (8.0, 8.0, 4.0)
    max_tilt: float = 0.35
    realism_force: bool = False

    def __post_init__(self):
        _require(self.preset in REALISM_PRESETS, "preset", f"one of {tuple(REALISM_PRESETS)}",
                 self.preset)
        for name in ("wind_mean",):
            v = _vector(self, name)
            _require(len(v) == 3 and _finite(v), name, "3 finite numbers (m/s)", v)
        for name in ("turbulence_sigma", "turbulence_length", "rate_gain", "max_body_rate",
                     "attitude_gain"):
            v = _vector(self, name)
            ok = len(v) == 3 and _finite(v) and min(v) >= 0
            if name != "turbulence_sigma":
                ok = ok and min(v) > 0
            _require(ok, name, "3 finite numbers >= 0 (> 0 for lengths, gains, rates)", v)
        scal = [f.name for f in dataclasses.fields(self)
                if f.type in ("float", float) and f.name not in ("air_density",)]
        _scalar(self, scal, "a finite number >= 0", lambda v: v >= 0)
        _scalar(self, ("air_density",), "a finite number > 0", lambda v: v > 0)
        _scalar(self, ("max_tilt",), "a number in (0, 1.2] (rad)", lambda v: 0 < v <= 1.2)
        for name in ("payload_mass_range", "payload_inertia_range", "link_length_range",
                     "quad_mass_range", "thrust_coeff_range", "motor_tau_range"):
            _require(getattr(self, name) < 1.0, name, "in [0, 1) (relative half-width)",
                     getattr(self, name))
        for name in ("obs_latency", "action_latency"):
            v = getattr(self, name)
            _require(_integer(v) and 0 <= v <= 100, name, "an integer in [0, 100]", v)
        for name in ("wind_direction_random", "realism_force"):
            _require(isinstance(getattr(self, name), (bool, np.bool_)), name, "a bool",
                     getattr(self, name))

    @classmethod
    def from_preset(cls, name: str, **fields) -> "RealismConfig":
        """The group of preset ``name`` (``REALISM_PRESETS``), ``fields`` overriding it."""
        _require(name in REALISM_PRESETS, "preset", f"one of {tuple(REALISM_PRESETS)}", name)
        return cls(preset=name, **{**REALISM_PRESETS[name], **fields})

    # which models are on (``slung_env.realism`` runs only those)
    @property
    def wind_on(self) -> bool:
        return any(self.wind_mean) or max(self.turbulence_sigma) > 0

    @property
    def drag_on(self) -> bool:
        return self.payload_drag > 0 or self.rotor_drag > 0

    @property
    def push_on(self) -> bool:
        return self.push_rate > 0 and self.push_impulse > 0

    @property
    def randomization_on(self) -> bool:
        return any(getattr(self, k) > 0 for k in (
            "payload_mass_range", "payload_inertia_range", "com_offset_range",
            "link_length_range", "quad_mass_range", "thrust_coeff_range", "motor_tau_range"))

    @property
    def sensors_on(self) -> bool:
        return self.obs_latency > 0 or any(
            getattr(self, f"{k}_{g}") > 0 for k in ("noise", "bias")
            for g in ("position", "velocity", "attitude", "rate", "link", "link_rate"))

    @property
    def sensors_link_on(self) -> bool:
        """Whether a sensor model of the link direction or rate is on."""
        return any(getattr(self, f"{k}_{g}") > 0 for k in ("noise", "bias")
                   for g in ("link", "link_rate"))

    @property
    def active(self) -> bool:
        """Whether any realism model is on (or ``realism_force``)."""
        return bool(self.realism_force or self.drag_on or self.push_on or self.randomization_on
                    or self.sensors_on or self.motor_tau > 0 or self.action_latency > 0)


#: The groups other than the task-dependent ``reward`` and ``options``.
_FIXED_GROUPS = {"system": SystemConfig, "timing": TimingConfig, "actuation": ActuationConfig,
                 "reset": ResetConfig, "termination": TerminationConfig,
                 "realism": RealismConfig}


# ---------------------------------------------------------------------------- EnvConfig
@dataclass(frozen=True)
class EnvConfig:
    """The configuration of one environment: a task name and its groups (see the module
    docstring). Build it with ``EnvConfig.make(...)`` (flat keywords) or from groups;
    ``EnvConfig()`` is the hover task with the paper's example."""

    task: str = "hover"
    system: SystemConfig = dataclasses.field(default_factory=SystemConfig)
    timing: TimingConfig = dataclasses.field(default_factory=TimingConfig)
    actuation: ActuationConfig = dataclasses.field(default_factory=ActuationConfig)
    reset: ResetConfig = dataclasses.field(default_factory=ResetConfig)
    termination: TerminationConfig = dataclasses.field(default_factory=TerminationConfig)
    realism: RealismConfig = dataclasses.field(default_factory=RealismConfig)
    reward: RewardConfig = None
    options: TaskOptions = None

    def __init__(self, task: str = "hover", system=None, timing=None, actuation=None,
                 reset=None, termination=None, reward=None, options=None, realism=None,
                 **fields):
        cls = _task_class(task)
        preset_timing = {}
        if "preset" in fields:              # the realism group starts from the preset
            name = fields.pop("preset")
            realism = RealismConfig.from_preset(name)
            if timing is None:              # ... and the timing from its PRESET_TIMING
                preset_timing = PRESET_TIMING.get(name, {})
        groups = {"system": system, "timing": timing, "actuation": actuation, "reset": reset,
                  "termination": termination, "reward": reward, "options": options,
                  "realism": realism}
        types = _group_types(cls)
        defaults = cls.default_groups()
        for name, value in groups.items():
            if value is None:
                value = defaults[name] if name in defaults else types[name]()
            _require(isinstance(value, types[name]), name,
                     f"a {types[name].__name__} (task {task!r})", value)
            groups[name] = value
        if preset_timing:
            groups["timing"] = dataclasses.replace(groups["timing"], **preset_timing)
        if fields:
            groups = _apply_flat(groups, fields, types, task)
        object.__setattr__(self, "task", task)
        for name, value in groups.items():
            object.__setattr__(self, name, value)

    # ------------------------------------------------------------------ flat access
    def __getattr__(self, name):
        # only reached for names that are not attributes: a field of one of the groups
        if name.startswith("_"):
            raise AttributeError(name)
        for group in ("system", "timing", "actuation", "reset", "termination", "reward",
                      "options", "realism"):
            g = self.__dict__.get(group)
            if g is not None and name in _field_names(type(g)):
                return getattr(g, name)
        raise AttributeError(f"'EnvConfig' has no attribute or field {name!r}")

    # ------------------------------------------------------------------ derived
    @property
    def n(self) -> int:
        return self.system.n

    @property
    def system_params(self) -> SystemParams:
        """The physical parameters: ``params`` if given, else built from the fields."""
        return self.system.system_params

    @property
    def target(self) -> tuple:
        return self.options.target

    @property
    def action_mode(self) -> str:
        return self.actuation.action_mode

    @property
    def physics_dt(self) -> float:
        return 1.0 / (self.timing.control_hz * self.timing.substeps)

    @property
    def control_dt(self) -> float:
        return 1.0 / self.timing.control_hz

    @property
    def max_steps(self) -> int:
        return int(round(self.timing.episode_seconds * self.timing.control_hz))

    @property
    def hover_thrusts(self) -> np.ndarray:
        """Hover share f_i (N) of each quad (``dynamics.hover_thrusts``, at the links' tilt
        ``hover_link_tilt_deg``; computed once)."""
        return _hover_thrusts(self.system).copy()

    @property
    def thrust_limit(self) -> float:
        """Thrust capability per quad (N)."""
        if self.actuation.max_thrust is not None:
            return float(self.actuation.max_thrust)
        return float(self.actuation.thrust_ratio * np.max(_hover_thrusts(self.system)))

    @property
    def moment_limits(self) -> np.ndarray:
        """Body-moment limits (N m) per axis.

        Default: an X-frame with arms of ``arm_length``; roll/pitch saturate when the two
        rotors of one side give full thrust (f_max / 4 each, lever arm_length / sqrt 2) and
        the other two none: ``arm_length f_max / (2 sqrt 2)``. Yaw: ``yaw_coefficient f_max``.
        """
        a = self.actuation
        if a.max_moment is not None:
            return np.array(a.max_moment, dtype=np.float64)
        fmax = self.thrust_limit
        mxy = a.arm_length * fmax / (2.0 * math.sqrt(2.0))
        return np.array([mxy, mxy, a.yaw_coefficient * fmax])

    @property
    def collision_distance(self) -> float:
        return self.termination.collision_distance

    # ------------------------------------------------------------------ physics checks
    def check(self) -> "EnvConfig":
        """The checks that need the dynamics (run when a task is built): the hover thrusts
        exist, ``max_thrust`` exceeds the largest hover share, and the hover configuration
        (tilted by ``hover_link_tilt_deg``) is not itself terminal (quad spacing >= the
        collision distance). Returns self."""
        try:
            f_hover = _hover_thrusts(self.system)
        except ValueError as exc:
            name = "hover_link_tilt_deg" if self.system.link_tilt else "params"
            raise ValueError(f"EnvConfig.{name}: {exc}") from exc
        mt = self.actuation.max_thrust
        if mt is not None:
            _require(float(mt) > float(np.max(f_hover)), "max_thrust",
                     f"a finite thrust (N) above the largest hover share {np.max(f_hover):.4f} N",
                     mt)
        self._check_step()
        if self.system_params.cable and self.realism.sensors_link_on:
            raise ValueError("EnvConfig: the sensor models of the link direction and rate "
                             "(noise_link, bias_link, noise_link_rate, bias_link_rate) are "
                             "rigid-link models; with link_model='cable' set them to 0")
        n = self.n
        if n >= 2:
            d = self.hover_spacing
            hint = ("" if self.system.link_tilt else
                    ", or tilt the links: hover_link_tilt_deg")
            _require(d >= self.collision_distance, "min_quad_distance",
                     f"at most the closest quad spacing at hover, {d:.4f} m (lower quad_radius, "
                     f"min_quad_distance, or n{hint})", self.collision_distance)
        return self

    def _check_step(self) -> None:
        """The physics step within RK4's accuracy range for the system's fastest mode
        (``dynamics.fastest_mode``, ``RK4_MAX_PHASE``), else a ``ValueError`` naming the
        substeps that would do."""
        from .physics.dynamics import RK4_MAX_PHASE, fastest_mode

        w, what = fastest_mode(self.system_params, self.thrust_limit)
        theta = w * self.physics_dt
        if theta > RK4_MAX_PHASE:
            hz = self.timing.control_hz
            need = math.ceil(w / (RK4_MAX_PHASE * hz))
            raise ValueError(
                f"EnvConfig.substeps: the physics step 1 / (control_hz {hz:g} x substeps "
                f"{self.timing.substeps}) = {self.physics_dt * 1e3:.4g} ms is beyond RK4's "
                f"accuracy range for this system's fastest mode ({what}, {w:.4g} rad/s): "
                f"omega dt = {theta:.3g} > {RK4_MAX_PHASE}; use substeps >= {need} at "
                f"control_hz {hz:g} (a physics step <= {RK4_MAX_PHASE / w * 1e3:.4g} ms)")

    @property
    def hover_spacing(self) -> float:
        """Closest distance (m) between two quads at the (tilted, ``hover_link_tilt_deg``)
        hover; inf for n = 1."""
        from .physics.dynamics import hover_state, quad_positions

        if self.n < 2:
            return math.inf
        p = self.system_params
        x = quad_positions(p, hover_state(p, link_tilt=self.system.link_tilt))
        return float(np.linalg.norm(x[:, None] - x[None], axis=-1)[np.triu_indices(self.n, 1)].min())

    # ------------------------------------------------------------------ (de)serialisation
    def replace(self, **changes) -> "EnvConfig":
        """A copy with some fields changed: flat field names, whole groups, or ``task``
        (a new task keeps the groups it shares with the old one's types; of a group whose
        type differs, e.g. the task options, it keeps the fields both types have where the
        old value is not the old type's default: ``neighbors=4`` stays, the new task's own
        defaults stand)."""
        task = changes.pop("task", self.task)
        groups = {name: changes.pop(name) for name in list(changes) if name in _GROUP_NAMES}
        current = {name: getattr(self, name) for name in _GROUP_NAMES}
        if "preset" in changes:             # a preset replaces the realism group
            current.pop("realism")
        if task != self.task:
            types = _group_types(_task_class(task))
            current = {k: v if type(v) is types[k] else _carried(v, types[k])
                       for k, v in current.items()}
        current.update(groups)
        return EnvConfig(task, **current, **changes)

    def to_dict(self) -> dict:
        """JSON-friendly nested dict (explicit ``params`` included); ``from_dict`` rebuilds it."""
        d = {"task": self.task}
        for name in _GROUP_NAMES:
            g = getattr(self, name)
            d[name] = {f.name: getattr(g, f.name) for f in dataclasses.fields(g)}
        p = self.system.params
        d["system"]["params"] = None if p is None else p.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "EnvConfig":
        """Rebuild from ``to_dict()``; the flat form (every field at the top level) is accepted
        too."""
        d = dict(d)
        task = d.pop("task", "hover")
        flat = {}
        for name in _GROUP_NAMES:
            if isinstance(d.get(name), dict):
                flat.update(d.pop(name))
        flat.update(d)
        if flat.get("params") is not None:
            flat["params"] = SystemParams.from_dict(flat["params"])
        return cls.make(task=task, **flat)

    @classmethod
    def make(cls, config: "EnvConfig | dict | None" = None, **overrides) -> "EnvConfig":
        """An ``EnvConfig`` from a config, a dict, or keyword arguments (validated). The
        ``task`` keyword picks the task (and its ``default_config()``)."""
        if config is None:
            base = {}
        elif isinstance(config, EnvConfig):
            return config.replace(**overrides) if overrides else config
        elif isinstance(config, dict):
            if any(isinstance(v, dict) for k, v in config.items() if k in _GROUP_NAMES):
                config = cls.from_dict(config)
                return config.replace(**overrides) if overrides else config
            base = dict(config)
        else:
            raise ValueError(f"config must be an EnvConfig, a dict or None, got {type(config).__name__}")
        base.update(overrides)
        return cls(**base)


_GROUP_NAMES = ("system", "timing", "actuation", "reset", "termination", "reward", "options",
                "realism")


# ---------------------------------------------------------------------------- helpers
@functools.lru_cache(maxsize=None)
def _field_names(group_type) -> frozenset:
    return frozenset(f.name for f in dataclasses.fields(group_type))


def _task_class(task):
    try:
        return task_class(task)
    except (KeyError, TypeError) as exc:
        raise ValueError(f"EnvConfig.task must be a registered task name, got {task!r} "
                         f"({exc.args[0] if exc.args else ''})") from None


def _carried(group, new_type):
    """A ``new_type`` group with the fields of ``group`` that ``new_type`` also has and that
    differ from their defaults in ``type(group)`` (the user's changes); the rest default."""
    old = {f.name: f for f in dataclasses.fields(group)}
    keep = {}
    for f in dataclasses.fields(new_type):
        o = old.get(f.name)
        if o is None or o.default is dataclasses.MISSING:
            continue
        value = getattr(group, f.name)
        if value != o.default:
            keep[f.name] = value
    return new_type(**keep)


def _group_types(cls) -> dict:
    return {**_FIXED_GROUPS, "reward": cls.Reward, "options": cls.Options}


def _apply_flat(groups: dict, fields: dict, types: dict, task: str) -> dict:
    """Route flat ``field=value`` keywords to their groups and rebuild those groups."""
    changes = {name: {} for name in groups}
    owner = {}
    for name, t in types.items():
        for f in _field_names(t):
            if f in owner:
                raise ValueError(f"EnvConfig: field {f!r} is in both the {owner[f]!r} and the "
                                 f"{name!r} groups of task {task!r}; field names must be unique")
            owner[f] = name
    unknown = sorted(k for k in fields if k not in owner)
    if unknown:
        raise ValueError(f"unknown EnvConfig field(s) {unknown} for task {task!r}")
    for k, v in fields.items():
        changes[owner[k]][k] = v
    out = dict(groups)
    for name, ch in changes.items():
        if ch:
            out[name] = dataclasses.replace(groups[name], **ch)
    return out


def _hover_thrusts(system: SystemConfig) -> np.ndarray:
    cached = system.__dict__.get("_hover_thrusts")
    if cached is None:
        from .physics.dynamics import hover_thrusts

        cached = hover_thrusts(system.system_params, link_tilt=system.link_tilt)
        cached.setflags(write=False)
        object.__setattr__(system, "_hover_thrusts", cached)
    return cached


__all__ = ["ActuationConfig", "EnvConfig", "PRESET_TIMING", "REALISM_PRESETS", "RealismConfig",
           "ResetConfig", "RewardConfig", "SystemConfig", "TaskOptions", "TerminationConfig",
           "TimingConfig"]
