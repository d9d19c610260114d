"""``EnvConfig``: every setting of the environments, validated in one place.

Units: SI (m, s, kg, N, N m); angles in DEGREES in this config (``*_deg`` fields) for
readability, converted once. The inertial frame has e3 DOWN (see ``slung_env.dynamics``).
All envs (PettingZoo, Gymnasium, vector) take the same config, as keyword arguments or an
``EnvConfig``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .dynamics import hover_state, hover_thrusts, quad_positions
from .params import PAPER_DIMS, QuadParams, SystemParams

ACTION_MODES = ("normalized", "physical")


def _require(cond: bool, name: str, rule: str, value) -> None:
    if not cond:
        raise ValueError(f"EnvConfig.{name} must be {rule}, got {value!r}")


def _finite(x) -> bool:
    try:
        return bool(np.all(np.isfinite(np.asarray(x, dtype=np.float64))))
    except (TypeError, ValueError):
        return False


@dataclass(frozen=True)
class EnvConfig:
    """Configuration of the slung-payload environments (defaults: the paper's example).

    System
        n, dims (payload box x, y, z; m), payload_mass (kg), quad_mass (kg),
        quad_inertia (diagonal, kg m^2), link_length (m), layout ("paper" or another of
        ``configuration.LAYOUTS``). ``params`` overrides all of these with an explicit
        ``SystemParams`` (any layout, unequal masses); its n must equal ``n``.
    Timing
        control_hz (actions per second), substeps (RK4 steps per action; physics
        dt = 1 / (control_hz * substeps)), episode_seconds (time limit -> truncated).
    Actuation
        max_thrust (N, per quad capability; default ``thrust_ratio`` x the largest hover
        share), arm_length (m), yaw_coefficient (m, yaw torque per newton of thrust),
        max_moment (N m per body axis; default from arm_length, see ``moment_limits``),
        action_mode ("normalized": Box(-1, 1); "physical": f in N, M in N m).
    Task
        target (m, inertial; the payload hover point).
    Reset perturbations (uniform, seeded)
        payload_offset (m per axis), payload_velocity (m/s per axis), payload_tilt_deg,
        payload_rate (rad/s per axis), link_tilt_deg, link_rate (rad/s per axis, kept
        perpendicular to the link), quad_tilt_deg, quad_rate (rad/s per axis).
    Termination
        max_position_error (m), max_payload_tilt_deg, max_quad_tilt_deg, quad_radius (m,
        rotor-tip radius), min_quad_distance (m; default 2 quad_radius: rotor discs touch),
        terminate_on_slack and min_tension (N; a cable cannot push).
    Reward weights
        See ``slung_env.task`` for the formula.
    """

    # --- system
    n: int = 3
    dims: tuple = PAPER_DIMS
    payload_mass: float = 1.5
    quad_mass: float = 0.755
    quad_inertia: tuple = (0.0820, 0.0845, 0.1377)
    link_length: float = 1.0
    layout: str = "paper"
    params: Optional[SystemParams] = None
    # --- timing
    control_hz: float = 100.0
    substeps: int = 2
    episode_seconds: float = 10.0
    # --- actuation
    thrust_ratio: float = 2.0
    max_thrust: Optional[float] = None
    arm_length: float = 0.1
    yaw_coefficient: float = 0.0135
    max_moment: Optional[tuple] = None
    action_mode: str = "normalized"
    # --- task
    target: tuple = (0.0, 0.0, 0.0)
    # --- reset perturbations
    payload_offset: float = 0.3
    payload_velocity: float = 0.1
    payload_tilt_deg: float = 0.0
    payload_rate: float = 0.1
    link_tilt_deg: float = 10.0
    link_rate: float = 0.1
    quad_tilt_deg: float = 5.0
    quad_rate: float = 0.1
    # --- termination
    max_position_error: float = 2.0
    max_payload_tilt_deg: float = 60.0
    max_quad_tilt_deg: float = 80.0
    quad_radius: float = 0.125
    min_quad_distance: Optional[float] = None
    terminate_on_slack: bool = True
    min_tension: float = 0.0
    # --- reward weights (see slung_env.task)
    w_position: float = 2.0
    w_attitude: float = 1.0
    w_velocity: float = 0.2
    w_payload_rate: float = 0.1
    w_link_tilt: float = 1.0
    w_link_rate: float = 0.05
    w_quad_tilt: float = 0.5
    w_quad_rate: float = 0.01
    w_thrust: float = 0.05
    w_moment: float = 0.02

    # ------------------------------------------------------------------ validation
    def __post_init__(self):
        n = self.n
        _require(isinstance(n, (int, np.integer)) and not isinstance(n, bool) and 1 <= n <= 64,
                 "n", "an integer in [1, 64]", n)
        object.__setattr__(self, "n", int(n))
        object.__setattr__(self, "dims", tuple(float(x) for x in np.ravel(self.dims)))
        object.__setattr__(self, "target", tuple(float(x) for x in np.ravel(self.target)))
        object.__setattr__(self, "quad_inertia", tuple(float(x) for x in np.ravel(self.quad_inertia)))
        _require(len(self.dims) == 3 and _finite(self.dims) and min(self.dims) > 0,
                 "dims", "three finite sizes > 0 (m)", self.dims)
        _require(len(self.target) == 3 and _finite(self.target), "target", "3 finite numbers (m)",
                 self.target)
        _require(len(self.quad_inertia) == 3 and _finite(self.quad_inertia)
                 and min(self.quad_inertia) > 0, "quad_inertia",
                 "three finite principal inertias > 0 (kg m^2)", self.quad_inertia)
        positive = ("payload_mass", "quad_mass", "link_length", "control_hz", "episode_seconds",
                    "thrust_ratio", "arm_length", "max_position_error", "quad_radius")
        for name in positive:
            v = getattr(self, name)
            _require(_finite(v) and np.ndim(v) == 0 and float(v) > 0, name, "a finite number > 0", v)
        nonneg = ("yaw_coefficient", "payload_offset", "payload_velocity", "payload_tilt_deg",
                  "payload_rate", "link_tilt_deg", "link_rate", "quad_tilt_deg", "quad_rate",
                  *(f.name for f in dataclasses.fields(self) if f.name.startswith("w_")))
        for name in nonneg:
            v = getattr(self, name)
            _require(_finite(v) and np.ndim(v) == 0 and float(v) >= 0, name, "a finite number >= 0", v)
        _require(isinstance(self.substeps, (int, np.integer)) and not isinstance(self.substeps, bool)
                 and 1 <= self.substeps <= 1000, "substeps", "an integer in [1, 1000]", self.substeps)
        _require(self.thrust_ratio > 1.0, "thrust_ratio", "> 1 (capability above the hover share)",
                 self.thrust_ratio)
        for name in ("payload_tilt_deg", "link_tilt_deg", "quad_tilt_deg"):
            _require(getattr(self, name) < 90.0, name, "in [0, 90) degrees", getattr(self, name))
        for name in ("max_payload_tilt_deg", "max_quad_tilt_deg"):
            v = getattr(self, name)
            _require(_finite(v) and 0 < v <= 180.0, name, "in (0, 180] degrees", v)
        _require(_finite(self.min_tension) and np.ndim(self.min_tension) == 0, "min_tension",
                 "a finite number (N)", self.min_tension)
        _require(self.action_mode in ACTION_MODES, "action_mode", f"one of {ACTION_MODES}",
                 self.action_mode)
        steps = self.episode_seconds * self.control_hz
        _require(abs(steps - round(steps)) < 1e-9 * max(1.0, steps) and round(steps) >= 1,
                 "episode_seconds", "a whole number (>= 1) of control periods (1/control_hz)",
                 self.episode_seconds)

        from .configuration import LAYOUTS

        _require(self.layout in LAYOUTS, "layout", f"one of {LAYOUTS}", self.layout)
        params = self.params
        if params is None:
            try:
                params = SystemParams.from_layout(
                    n, self.dims, self.payload_mass,
                    QuadParams(self.quad_mass, np.diag(self.quad_inertia)), self.link_length,
                    self.layout)
            except ValueError as exc:
                raise ValueError(f"EnvConfig: {exc}") from exc
        else:
            _require(isinstance(params, SystemParams), "params", "a SystemParams or None", params)
            _require(params.n == n, "params", f"a SystemParams with n = {n} (EnvConfig.n)",
                     f"n = {params.n}")
        object.__setattr__(self, "_system", params)
        try:
            f_hover = hover_thrusts(params)
        except ValueError as exc:
            raise ValueError(f"EnvConfig.params: {exc}") from exc

        if self.max_thrust is not None:
            _require(_finite(self.max_thrust) and float(self.max_thrust) > float(np.max(f_hover)),
                     "max_thrust", f"a finite thrust (N) above the largest hover share "
                     f"{np.max(f_hover):.4f} N", self.max_thrust)
        if self.max_moment is not None:
            mm = np.asarray(self.max_moment, dtype=np.float64).ravel()
            _require(mm.shape == (3,) and _finite(mm) and np.all(mm > 0), "max_moment",
                     "three finite moments > 0 (N m)", self.max_moment)
            object.__setattr__(self, "max_moment", tuple(float(x) for x in mm))
        if self.min_quad_distance is not None:
            v = self.min_quad_distance
            _require(_finite(v) and np.ndim(v) == 0 and float(v) >= 0, "min_quad_distance",
                     "a finite distance >= 0 (m)", v)
        # the hover configuration itself must not be terminal
        if n >= 2:
            x = quad_positions(params, hover_state(params))
            d = np.linalg.norm(x[:, None] - x[None], axis=-1)[np.triu_indices(n, 1)].min()
            _require(d >= self.collision_distance, "min_quad_distance",
                     f"at most the closest quad spacing at hover, {d:.4f} m (lower quad_radius, "
                     "min_quad_distance, or n)", self.collision_distance)

    # ------------------------------------------------------------------ derived
    @property
    def system(self) -> SystemParams:
        """The physical parameters: ``params`` if given, else built from the fields above."""
        return self._system

    @property
    def physics_dt(self) -> float:
        return 1.0 / (self.control_hz * self.substeps)

    @property
    def control_dt(self) -> float:
        return 1.0 / self.control_hz

    @property
    def max_steps(self) -> int:
        return int(round(self.episode_seconds * self.control_hz))

    @property
    def hover_thrusts(self) -> np.ndarray:
        """Hover share f_i (N) of each quad (``dynamics.hover_thrusts``)."""
        return hover_thrusts(self.system)

    @property
    def thrust_limit(self) -> float:
        """Thrust capability per quad (N)."""
        if self.max_thrust is not None:
            return float(self.max_thrust)
        return float(self.thrust_ratio * np.max(self.hover_thrusts))

    @property
    def moment_limits(self) -> np.ndarray:
        """Body-moment limits (N m) per axis.

        Default: an X-frame with arms of ``arm_length``; roll/pitch saturate when the two
        rotors of one side give full thrust (f_max / 4 each, lever arm_length / sqrt 2) and
        the other two none: ``arm_length f_max / (2 sqrt 2)``. Yaw: ``yaw_coefficient f_max``.
        """
        if self.max_moment is not None:
            return np.array(self.max_moment, dtype=np.float64)
        fmax = self.thrust_limit
        mxy = self.arm_length * fmax / (2.0 * math.sqrt(2.0))
        return np.array([mxy, mxy, self.yaw_coefficient * fmax])

    @property
    def collision_distance(self) -> float:
        if self.min_quad_distance is not None:
            return float(self.min_quad_distance)
        return 2.0 * float(self.quad_radius)

    # ------------------------------------------------------------------ (de)serialisation
    def replace(self, **changes) -> "EnvConfig":
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """JSON-friendly dict (explicit ``params`` included); ``from_dict`` rebuilds it."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["params"] = None if self.params is None else self.params.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "EnvConfig":
        d = dict(d)
        if d.get("params") is not None:
            d["params"] = SystemParams.from_dict(d["params"])
        return cls(**d)

    @classmethod
    def make(cls, config: "EnvConfig | dict | None" = None, **overrides) -> "EnvConfig":
        """An ``EnvConfig`` from a config, a dict, or keyword arguments (validated)."""
        if config is None:
            base = {}
        elif isinstance(config, EnvConfig):
            return config.replace(**overrides) if overrides else config
        elif isinstance(config, dict):
            base = dict(config)
        else:
            raise ValueError(f"config must be an EnvConfig, a dict or None, got {type(config).__name__}")
        unknown = set(base) | set(overrides)
        unknown -= {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"unknown EnvConfig field(s): {sorted(unknown)}")
        base.update(overrides)
        return cls(**base)
