"""Physical parameters of the payload, the quadrotors and the whole system.

All values are SI: kilograms, metres, seconds, kg m^2. Inertias are about the body's
centre of mass, in its body frame. Attachment points ``rho`` are in the payload body frame
(origin at the payload centre of mass, e3 pointing DOWN, so the top face is at negative z).

Every dataclass validates itself on construction and raises a ``ValueError`` that names
the offending field and the allowed range. Arrays are copied, cast to float64 and made
read-only, so a ``SystemParams`` can be shared safely between environments.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .design.layouts import attachment_points

#: Standard gravity (m/s^2), the paper's value.
G = 9.81
#: The link models (``SystemParams.link_model``): rigid massless links (the paper's model)
#: or tension-only elastic cables (``docs/cables.md``).
LINK_MODELS = ("rigid", "cable")
#: Default cable stiffness k (N/m) of a 1 m cable: an axial rigidity EA = k l = 1.5 kN, that
#: of a 1 mm nylon monofilament (E ~ 2 GPa); at the paper's hover each cable stretches by
#: 3.3 mm (0.33 %), and the stiffest mode stays well inside RK4's accuracy range at the
#: default 5 ms step (``docs/cables.md``).
DEFAULT_CABLE_STIFFNESS = 1500.0
#: Default cable damping c (N s/m): about 2 % of critical for the paper's cable mode,
#: within the 1-5 % loss of polymer ropes.
DEFAULT_CABLE_DAMPING = 0.75


# --------------------------------------------------------------------------- validation
def _finite_array(name: str, value, shape: tuple | None = None) -> np.ndarray:
    try:
        kind = np.asarray(value).dtype.kind
    except (TypeError, ValueError):
        kind = "O"
    if kind not in "iuf":                   # no strings, booleans, complex or objects
        raise ValueError(f"{name} must be numeric (real numbers), got {value!r}")
    arr = np.array(value, dtype=np.float64)
    if shape is not None and arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr!r}")
    return arr


def _positive(name: str, value) -> np.ndarray:
    arr = _finite_array(name, value)
    if np.any(arr <= 0.0):
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return arr


def _inertia(name: str, value) -> np.ndarray:
    J = _finite_array(name, value, (3, 3))
    scale = max(float(np.max(np.abs(J))), 1e-300)
    if not np.allclose(J, J.T, rtol=0.0, atol=1e-12 * scale):
        raise ValueError(f"{name} must be symmetric, got {J.tolist()}")
    lam = np.linalg.eigvalsh(J)
    if np.min(lam) <= 0.0:
        raise ValueError(f"{name} must be positive definite (all eigenvalues > 0), got {J.tolist()}")
    # a rigid body's principal moments satisfy the triangle inequality (J1 <= J2 + J3, ...)
    if lam[2] > (lam[0] + lam[1]) * (1.0 + 1e-9):
        raise ValueError(f"{name} is not the inertia of any rigid body: its principal moments "
                         f"{lam.round(12).tolist()} break the triangle inequality (the largest, "
                         f"{lam[2]:.6g}, must be <= the sum of the other two, "
                         f"{lam[0] + lam[1]:.6g})")
    return J


def _per_quad(name: str, value, n: int) -> np.ndarray:
    """A finite (n,) array from a scalar (broadcast) or n numbers."""
    arr = _finite_array(name, value)
    arr = np.full(n, float(arr)) if arr.ndim == 0 else arr
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a number or have shape (n,) = ({n},), got {arr.shape}")
    return arr


def _readonly(arr: np.ndarray) -> np.ndarray:
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    arr.setflags(write=False)
    return arr


def box_inertia(mass: float, dims: Sequence[float]) -> np.ndarray:
    """Inertia (kg m^2) of a solid box of ``mass`` (kg) and sides ``dims = (a, b, c)`` (m)."""
    a, b, c = _positive("dims", dims).reshape(3)
    m = float(_positive("mass", mass))
    return m / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])


# --------------------------------------------------------------------------- components
@dataclass(frozen=True)
class PayloadParams:
    """Rigid-body payload: mass ``m0`` (kg) and inertia ``J0`` (kg m^2, body frame)."""

    m0: float
    J0: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "m0", float(_positive("m0", self.m0)))
        object.__setattr__(self, "J0", _readonly(_inertia("J0", self.J0)))

    @classmethod
    def box(cls, m0: float, dims: Sequence[float]) -> "PayloadParams":
        """A solid box of mass ``m0`` (kg) and sides ``dims = (x, y, z)`` (m)."""
        return cls(m0, box_inertia(m0, dims))


@dataclass(frozen=True)
class QuadParams:
    """One quadrotor: mass ``m`` (kg) and inertia ``J`` (kg m^2, body frame)."""

    m: float
    J: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "m", float(_positive("m", self.m)))
        object.__setattr__(self, "J", _readonly(_inertia("J", self.J)))

    @classmethod
    def paper(cls) -> "QuadParams":
        """The paper's quadrotor: 0.755 kg, J = diag(0.0820, 0.0845, 0.1377) kg m^2."""
        return cls(0.755, np.diag([0.0820, 0.0845, 0.1377]))


#: The paper's payload box (x, y, z), metres.
PAPER_DIMS = (1.0, 0.8, 0.2)


# --------------------------------------------------------------------------- system
@dataclass(frozen=True)
class SystemParams:
    """The whole system: one payload and ``n`` quadrotors on rigid massless links.

    Parameters
    ----------
    m0 : payload mass (kg), > 0.
    J0 : (3, 3) payload inertia (kg m^2, payload body frame), symmetric positive definite.
    rho : (n, 3) attachment points (m, payload body frame, e3 down).
    m : (n,) quad masses (kg), > 0. A scalar is broadcast to all quads.
    J : (n, 3, 3) quad inertias (kg m^2, quad body frames). A single (3, 3) is broadcast.
    l : (n,) link lengths (m), > 0; a cable's rest length. A scalar is broadcast.
    g : gravity (m/s^2), > 0.
    link_model : ``"rigid"`` (massless rigid links, the default) or ``"cable"``
        (tension-only elastic cables: ``T = max(0, k (d - l) + c d')`` where stretched).
    cable_stiffness : (n,) k (N/m), > 0 (used by cables only). A scalar is broadcast.
    cable_damping : (n,) c (N s/m), >= 0 (used by cables only). A scalar is broadcast.
    """

    m0: float
    J0: np.ndarray
    rho: np.ndarray
    m: np.ndarray
    J: np.ndarray
    l: np.ndarray
    g: float = G
    link_model: str = "rigid"
    cable_stiffness: np.ndarray = DEFAULT_CABLE_STIFFNESS
    cable_damping: np.ndarray = DEFAULT_CABLE_DAMPING
    # derived, read-only; not part of the constructor
    J0inv: np.ndarray = field(init=False, repr=False, compare=False)
    Jinv: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        payload = PayloadParams(self.m0, self.J0)
        rho = _finite_array("rho", self.rho)
        if rho.ndim != 2 or rho.shape[1] != 3 or rho.shape[0] < 1:
            raise ValueError(f"rho must have shape (n, 3) with n >= 1, got {rho.shape}")
        n = rho.shape[0]
        m = _finite_array("m", self.m)
        m = np.full(n, float(m)) if m.ndim == 0 else m
        if m.shape != (n,):
            raise ValueError(f"m must have shape (n,) = ({n},) to match rho, got {m.shape}")
        _positive("m", m)
        l = _finite_array("l", self.l)
        l = np.full(n, float(l)) if l.ndim == 0 else l
        if l.shape != (n,):
            raise ValueError(f"l must have shape (n,) = ({n},) to match rho, got {l.shape}")
        _positive("l", l)
        J = _finite_array("J", self.J)
        if J.shape == (3, 3):
            J = np.broadcast_to(J, (n, 3, 3)).copy()
        if J.shape != (n, 3, 3):
            raise ValueError(f"J must have shape (n, 3, 3) = ({n}, 3, 3) to match rho, got {J.shape}")
        for i in range(n):
            _inertia(f"J[{i}]", J[i])
        g = float(_positive("g", self.g))
        if not (isinstance(self.link_model, str) and self.link_model in LINK_MODELS):
            raise ValueError(f"link_model must be one of {LINK_MODELS}, got {self.link_model!r}")
        k = _per_quad("cable_stiffness", self.cable_stiffness, n)
        _positive("cable_stiffness", k)
        c = _per_quad("cable_damping", self.cable_damping, n)
        if np.any(c < 0.0):
            raise ValueError(f"cable_damping must be >= 0 (N s/m), got {self.cable_damping!r}")

        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        set_("m0", payload.m0)
        set_("J0", payload.J0)
        set_("rho", _readonly(rho))
        set_("m", _readonly(m))
        set_("J", _readonly(J))
        set_("l", _readonly(l))
        set_("g", g)
        set_("cable_stiffness", _readonly(k))
        set_("cable_damping", _readonly(c))
        set_("J0inv", _readonly(np.linalg.inv(payload.J0)))
        set_("Jinv", _readonly(np.linalg.inv(J)))

    # ------------------------------------------------------------------ views
    @property
    def n(self) -> int:
        """Number of quadrotors."""
        return self.rho.shape[0]

    @property
    def state_dim(self) -> int:
        """Length of the packed state: 18 + 18 n."""
        return 18 + 18 * self.n

    @property
    def cable(self) -> bool:
        """Whether the links are cables (``link_model == "cable"``)."""
        return self.link_model == "cable"

    @property
    def total_mass(self) -> float:
        return self.m0 + float(np.sum(self.m))

    @property
    def payload(self) -> PayloadParams:
        return PayloadParams(self.m0, self.J0)

    def quad(self, i: int) -> QuadParams:
        return QuadParams(self.m[i], self.J[i])

    def __eq__(self, other) -> bool:  # arrays: compare by value
        if not isinstance(other, SystemParams):
            return NotImplemented
        return (self.m0 == other.m0 and self.g == other.g and self.n == other.n
                and self.link_model == other.link_model
                and all(np.array_equal(getattr(self, k), getattr(other, k))
                        for k in ("J0", "rho", "m", "J", "l", "cable_stiffness",
                                  "cable_damping")))

    __hash__ = None  # mutable-looking arrays: not hashable

    def to_dict(self) -> dict:
        """JSON-friendly dict; ``SystemParams.from_dict`` rebuilds it exactly."""
        return {"m0": self.m0, "J0": self.J0.tolist(), "rho": self.rho.tolist(),
                "m": self.m.tolist(), "J": self.J.tolist(), "l": self.l.tolist(), "g": self.g,
                "link_model": self.link_model, "cable_stiffness": self.cable_stiffness.tolist(),
                "cable_damping": self.cable_damping.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "SystemParams":
        """Rebuild from ``to_dict()`` (the link-model keys may be absent: rigid links)."""
        return cls(d["m0"], d["J0"], d["rho"], d["m"], d["J"], d["l"], d.get("g", G),
                   d.get("link_model", "rigid"),
                   d.get("cable_stiffness", DEFAULT_CABLE_STIFFNESS),
                   d.get("cable_damping", DEFAULT_CABLE_DAMPING))

    def replace(self, **changes) -> "SystemParams":
        """A copy with some constructor fields changed (validated again), e.g.
        ``p.replace(link_model="cable", cable_stiffness=1500.0)``."""
        d = {"m0": self.m0, "J0": self.J0, "rho": self.rho, "m": self.m,
             "J": self.J, "l": self.l, "g": self.g, "link_model": self.link_model}
        for k in ("cable_stiffness", "cable_damping"):      # uniform: follows a new n
            v = getattr(self, k)
            d[k] = float(v[0]) if np.all(v == v[0]) else v
        d.update(changes)
        return SystemParams(**d)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_layout(cls, n: int, dims: Sequence[float] = PAPER_DIMS, m0: float = 1.5,
                    quad: QuadParams | None = None, l: float = 1.0, layout: str = "paper",
                    g: float = G) -> "SystemParams":
        """The geometric hover layout (``design.layouts.attachment_points``) for any n.

        ``dims`` are the payload box sides (x, y, z) in metres, ``m0`` its mass (kg),
        ``quad`` the (identical) quadrotors, ``l`` the link length (m).
        """
        quad = QuadParams.paper() if quad is None else quad
        payload = PayloadParams.box(m0, dims)
        rho = attachment_points(n, dims, layout=layout)
        return cls(payload.m0, payload.J0, rho, quad.m, quad.J, l, g)

    @classmethod
    def paper_example(cls, n: int = 3) -> "SystemParams":
        """The paper's example: 1.5 kg 1.0 x 0.8 x 0.2 m box, 0.755 kg quads, 1 m links."""
        return cls.from_layout(n)
