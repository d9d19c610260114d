"""The one table of array layouts: the packed physics state, the task's observation and
global state, and the external-wrench input. Everything that reads one of these arrays
reads it by name from here (``SlungState``, the kernels, the controllers, evaluation,
training); nothing else writes a literal slice.

Packed physics state (``SlungState.data``, ``physics_state_dim(n) = 18 + 18 n``), the same
length for both link models; the per-quad block names its fields by link model
(``quad_fields(link_model)``)::

    x0 (3) v0 (3) R0 (9, row-major) Omega0 (3) | per quad:
        rigid links: q (3) omega (3) R (9) Omega (3)
        cables:      x (3) v (3)     R (9) Omega (3)

Rigid links: ``q`` is the unit link direction from the quad to its attachment point and
``omega`` its angular velocity (inertial); the quad's position is derived. Cables: the
quad's position ``x`` and velocity ``v`` (inertial) are states, and the cable's direction
and stretch are derived. ``R`` and ``Omega`` sit at the same offsets in both.

Hover observation of quad i (``observation_structure(n)``, ``obs_dim(n) = 43 + 6 (n - 1)``)
and the global state (``global_state_structure(n)``, ``global_state_dim(n) = 18 + 22 n``)
are documented with their frames and scales in ``slung_env.tasks.hover``.

With ``neighbors=K`` (a task option, off by default) the observation has a size that does
not depend on n (``obs_dim(n, K) = 43 + 5 + 7 K``): the same own part, then the team block
(``TEAM_FIELDS``: the payload's nominal mass and box, the team size) and K neighbour slots
(``NEIGHBOR_FIELDS``: the K nearest other attached quads, nearest first, with a mask)::

    own part (43) | payload_mass (1) payload_dims (3) team_size (1)
    | per neighbour slot k < K: relative_position (3) relative_velocity (3) present (1)

External wrench per system (``wrench_dim(n) = 6 + 6 n``, see ``Task.wrench``)::

    payload force (3, inertial, N) payload torque (3, payload body frame, N m)
    | per quad: force (3, inertial, N) torque (3, quad body frame, N m)

The tables are ordered dicts ``name -> (offset, size)``; ``structure(...)`` turns them into
``name -> slice``. Sizes are fixed here so the compiled kernels can use the offsets as
compile-time constants.
"""

from __future__ import annotations

#: Payload block of the packed state: name -> (offset, size).
PAYLOAD_FIELDS = {"x0": (0, 3), "v0": (3, 3), "R0": (6, 9), "Omega0": (15, 3)}
PAYLOAD_DIM = 18
#: Per-quad block of the packed state (quad i starts at ``PAYLOAD_DIM + QUAD_DIM i``).
QUAD_FIELDS = {"q": (0, 3), "omega": (3, 3), "R": (6, 9), "Omega": (15, 3)}
QUAD_DIM = 18
#: The per-quad block of the cable model: the quad's position and velocity are states.
CABLE_QUAD_FIELDS = {"x": (0, 3), "v": (3, 3), "R": (6, 9), "Omega": (15, 3)}
#: Link model -> its per-quad fields (``SystemParams.link_model``).
LINK_MODELS = {"rigid": QUAD_FIELDS, "cable": CABLE_QUAD_FIELDS}
assert all(f["R"] == QUAD_FIELDS["R"] and f["Omega"] == QUAD_FIELDS["Omega"]
           for f in LINK_MODELS.values()), "the attitude fields are shared by the link models"

#: The hover observation of one quad: shared payload part, own part, then the others.
OBS_FIELDS = {
    "position_error": (0, 3),     # x0 - target, target frame
    "velocity": (3, 3),           # v0, target frame
    "attitude": (6, 9),           # R0, row-major
    "body_rate": (15, 3),         # Omega0, payload frame
    "link": (18, 3),              # R0^T q_i
    "link_rate": (21, 3),         # R0^T omega_i
    "quad_attitude": (24, 9),     # R0^T R_i, row-major
    "quad_rate": (33, 3),         # Omega_i, quad body frame, / 5 rad/s
    "rho": (36, 3),               # own attachment point, payload frame
    "last_action": (39, 4),       # own last action, normalized
}
OBS_OWN_DIM = 43
#: Per other quad k (j = (i + 1 + k) mod n), at ``OBS_OWN_DIM + OTHER_DIM k``.
OTHER_FIELDS = {"relative_position": (0, 3), "relative_velocity": (3, 3)}
OTHER_DIM = 6
#: With ``neighbors=K``: the team block, at ``OBS_OWN_DIM``, ...
TEAM_FIELDS = {"payload_mass": (0, 1), "payload_dims": (1, 3), "team_size": (4, 1)}
TEAM_DIM = 5
#: ... then neighbour slot k (the k-th nearest other attached quad) at
#: ``OBS_OWN_DIM + TEAM_DIM + NEIGHBOR_DIM k``; an empty slot is zeros with present = 0.
NEIGHBOR_FIELDS = {"relative_position": (0, 3), "relative_velocity": (3, 3), "present": (6, 1)}
NEIGHBOR_DIM = 7

#: The global state: the payload part (as in the observation), then per quad.
GLOBAL_PAYLOAD_FIELDS = {"position_error": (0, 3), "velocity": (3, 3), "attitude": (6, 9),
                         "body_rate": (15, 3)}
GLOBAL_PAYLOAD_DIM = 18
GLOBAL_QUAD_FIELDS = {"link": (0, 3), "link_rate": (3, 3), "attitude": (6, 9),
                      "rate": (15, 3), "last_action": (18, 4)}
GLOBAL_QUAD_DIM = 22

#: External wrench input per system.
WRENCH_PAYLOAD_FIELDS = {"force": (0, 3), "torque": (3, 3)}
WRENCH_PAYLOAD_DIM = 6
WRENCH_QUAD_FIELDS = {"force": (0, 3), "torque": (3, 3)}
WRENCH_QUAD_DIM = 6


def physics_state_dim(n: int) -> int:
    """Length of the packed physics state (``SlungState``): 18 + 18 n."""
    return PAYLOAD_DIM + QUAD_DIM * n


def quad_offset(i: int) -> int:
    """Offset of quad i's block in the packed physics state."""
    return PAYLOAD_DIM + QUAD_DIM * i


def obs_dim(n: int, neighbors: int | None = None) -> int:
    """Length of one quad's hover observation: 43 + 6 (n - 1); with ``neighbors=K``,
    43 + 5 + 7 K whatever n."""
    if neighbors is not None:
        return OBS_OWN_DIM + TEAM_DIM + NEIGHBOR_DIM * neighbors
    return OBS_OWN_DIM + OTHER_DIM * (n - 1)


def global_state_dim(n: int) -> int:
    """Length of the global state (``state()``): 18 + 22 n."""
    return GLOBAL_PAYLOAD_DIM + GLOBAL_QUAD_DIM * n


def wrench_dim(n: int) -> int:
    """Length of one system's external-wrench row: 6 + 6 n."""
    return WRENCH_PAYLOAD_DIM + WRENCH_QUAD_DIM * n


def _sl(offset: int, size: int) -> slice:
    return slice(offset, offset + size)


def observation_structure(n: int, neighbors: int | None = None) -> dict:
    """``name -> slice`` of one quad's hover observation (as Gymnasium's ant_v5
    ``observation_structure``). Other quad k's fields are ``"others[k].relative_position"``
    and ``"others[k].relative_velocity"``; ``"others"`` is their whole block. With
    ``neighbors=K``: the team block's fields (``"payload_mass"``, ``"payload_dims"``,
    ``"team_size"``; ``"team"`` the block), then ``"neighbors[k].<field>"`` of
    ``NEIGHBOR_FIELDS`` per slot (``"neighbors"`` the block)."""
    out = {k: _sl(*v) for k, v in OBS_FIELDS.items()}
    if neighbors is not None:
        for name, (o, s) in TEAM_FIELDS.items():
            out[name] = _sl(OBS_OWN_DIM + o, s)
        out["team"] = _sl(OBS_OWN_DIM, TEAM_DIM)
        base = OBS_OWN_DIM + TEAM_DIM
        for k in range(neighbors):
            for name, (o, s) in NEIGHBOR_FIELDS.items():
                out[f"neighbors[{k}].{name}"] = _sl(base + NEIGHBOR_DIM * k + o, s)
        out["neighbors"] = slice(base, obs_dim(n, neighbors))
        return out
    for k in range(n - 1):
        base = OBS_OWN_DIM + OTHER_DIM * k
        for name, (o, s) in OTHER_FIELDS.items():
            out[f"others[{k}].{name}"] = _sl(base + o, s)
    out["others"] = slice(OBS_OWN_DIM, obs_dim(n))
    return out


def global_state_structure(n: int) -> dict:
    """``name -> slice`` of the global state: the payload fields, then
    ``"quad[i].<field>"`` for every quad."""
    out = {k: _sl(*v) for k, v in GLOBAL_PAYLOAD_FIELDS.items()}
    for i in range(n):
        base = GLOBAL_PAYLOAD_DIM + GLOBAL_QUAD_DIM * i
        for name, (o, s) in GLOBAL_QUAD_FIELDS.items():
            out[f"quad[{i}].{name}"] = _sl(base + o, s)
    return out


def state_structure(n: int, link_model: str = "rigid") -> dict:
    """``name -> slice`` of the packed physics state: payload fields, then
    ``"quad[i].<field>"`` (the fields of ``link_model``)."""
    out = {k: _sl(*v) for k, v in PAYLOAD_FIELDS.items()}
    for i in range(n):
        for name, (o, s) in quad_fields(link_model).items():
            out[f"quad[{i}].{name}"] = _sl(quad_offset(i) + o, s)
    return out


def wrench_structure(n: int) -> dict:
    """``name -> slice`` of one external-wrench row: ``payload.force``,
    ``payload.torque``, then ``quad[i].force`` and ``quad[i].torque``."""
    out = {f"payload.{k}": _sl(*v) for k, v in WRENCH_PAYLOAD_FIELDS.items()}
    for i in range(n):
        base = WRENCH_PAYLOAD_DIM + WRENCH_QUAD_DIM * i
        for name, (o, s) in WRENCH_QUAD_FIELDS.items():
            out[f"quad[{i}].{name}"] = _sl(base + o, s)
    return out


def quad_fields(link_model: str = "rigid") -> dict:
    """The per-quad fields of the packed state for ``link_model`` (``LINK_MODELS``)."""
    try:
        return LINK_MODELS[link_model]
    except KeyError:
        raise ValueError(f"link_model must be one of {tuple(LINK_MODELS)}, "
                         f"got {link_model!r}") from None


def quad_field(S, name: str, n: int, link_model: str = "rigid"):
    """View (B, n, size) of per-quad field ``name`` (``quad_fields(link_model)``) of packed
    states S (B, 18 + 18 n)."""
    fields = quad_fields(link_model)
    if name not in fields:
        raise AttributeError(f"the {link_model} link model's state has no per-quad field "
                             f"{name!r}; its fields are {tuple(fields)}")
    o, s = fields[name]
    return S[..., PAYLOAD_DIM:].reshape(S.shape[:-1] + (n, QUAD_DIM))[..., o:o + s]
