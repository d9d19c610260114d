"""An independent MuJoCo reference model of the cable-suspended system (test-only helper).

The model is built from a ``SystemParams`` with ``link_model="cable"`` as an MJCF string, in
our inertial frame (e3 DOWN: MuJoCo's world z axis is our e3, gravity ``(0, 0, +g)``):

* ``payload`` and ``quad_i``: free bodies (mass ``m0`` / ``m_i``, inertia ``J0`` / ``J_i`` at
  their centres of mass). Nothing joins them but the cables.
* Cable i: a spatial tendon from the site ``att_i`` at ``rho_i`` on the payload to the site
  ``quad_i`` at quad i's centre of mass, with ``stiffness = k_i`` and
  ``springlength = "0 l_i"``: MuJoCo's dead band, no spring force while the tendon's length
  is in [0, l_i] and ``-k_i (length - l_i)`` beyond. MuJoCo's tendon damping also acts on a
  slack tendon (ours does not), so the reference has none: compare at ``cable_damping = 0``.
* Inputs: per quad four ``motor`` actuators on its site, gears in the quad BODY frame: thrust
  ``ctrl = f_i`` along ``-e3`` and the three body moments ``M_i`` (re-evaluated at every RK4
  stage with the current attitude).
* Options: RK4, no contacts, constraints, limits or joint damping; tendon springs on.

State mapping: a free joint's ``qpos`` is position and quaternion ``(w, x, y, z)``, its
``qvel`` the linear velocity (world frame) and the angular velocity in the BODY frame: our
``x0, R0, v0, Omega0`` and ``x_i, R_i, v_i, Omega_i`` directly.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from slung_env.params import SystemParams
from slung_env.physics.dynamics import SlungState

from .mujoco_model import (_fmt, _fullinertia, header, mat2quat, motors, quat2mat, sampling,
                           set_inputs)

TIMESTEP = 1e-4


def mjcf(params: SystemParams, timestep: float = TIMESTEP) -> str:
    """The MJCF text of the cable reference model."""
    if not params.cable:
        raise ValueError("the cable reference model needs params with link_model='cable'")
    bodies, sites, tendons, acts = [], [], [], []
    for i in range(params.n):
        sites.append(f"""
      <site name="att{i}" pos="{_fmt(params.rho[i])}"/>""")
        bodies.append(f"""
    <body name="quad{i}" pos="0 0 0">
      <freejoint name="quad{i}"/>
      <inertial pos="0 0 0" mass="{float(params.m[i])!r}" fullinertia="{_fullinertia(params.J[i])}"/>
      <site name="quad{i}" pos="0 0 0"/>
    </body>""")
        tendons.append(f"""
    <spatial name="cable{i}" stiffness="{float(params.cable_stiffness[i])!r}" damping="0"
             springlength="0 {float(params.l[i])!r}">
      <site site="att{i}"/>
      <site site="quad{i}"/>
    </spatial>""")
        acts.append(motors(i))
    return f"""{header("slung_payload_cable_reference", params, timestep, 'spring="enable"')}
  <worldbody>
    <body name="payload" pos="0 0 0">
      <freejoint name="payload"/>
      <inertial pos="0 0 0" mass="{params.m0!r}" fullinertia="{_fullinertia(params.J0)}"/>{''.join(sites)}
    </body>{''.join(bodies)}
  </worldbody>
  <tendon>{''.join(tendons)}
  </tendon>
  <actuator>{''.join(acts)}
  </actuator>
</mujoco>
"""


@dataclass
class CableReference:
    """A compiled cable reference model with the free joints' addresses."""

    params: SystemParams
    model: mujoco.MjModel
    data: mujoco.MjData
    qpos: np.ndarray        # qpos address of each free joint: payload, then the quads
    qvel: np.ndarray        # qvel address of each


def build(params: SystemParams, timestep: float = TIMESTEP) -> CableReference:
    model = mujoco.MjModel.from_xml_string(mjcf(params, timestep))
    joint = lambda name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)  # noqa: E731
    js = [joint("payload")] + [joint(f"quad{i}") for i in range(params.n)]
    assert model.nu == 4 * params.n and model.ntendon == params.n
    return CableReference(params, model, mujoco.MjData(model), model.jnt_qposadr[js],
                          model.jnt_dofadr[js])


def _bodies(state: SlungState):
    """(x, v, R, Omega) of the payload, then of each quad."""
    yield state.x0, state.v0, np.array(state.R0), state.Omega0
    for i in range(state.n):
        yield state.x[i], state.v[i], np.array(state.R[i]), state.Omega[i]


def set_state(ref: CableReference, state: SlungState) -> None:
    """Write an unbatched cable-model ``SlungState`` into ``ref.data``."""
    d = ref.data
    for (x, v, R, Om), a, b in zip(_bodies(state), ref.qpos, ref.qvel):
        d.qpos[a:a + 3] = x
        d.qpos[a + 3:a + 7] = mat2quat(R)
        d.qvel[b:b + 3] = v
        d.qvel[b + 3:b + 6] = Om
    mujoco.mj_forward(ref.model, d)


def get_state(ref: CableReference) -> SlungState:
    """Read ``ref.data`` back as a cable-model ``SlungState``."""
    d = ref.data
    n = ref.params.n
    parts = [(np.array(d.qpos[a:a + 3]), np.array(d.qvel[b:b + 3]), quat2mat(d.qpos[a + 3:a + 7]),
              np.array(d.qvel[b + 3:b + 6])) for a, b in zip(ref.qpos, ref.qvel)]
    quads = parts[1:]
    return SlungState.cable(*parts[0], np.array([p[0] for p in quads]),
                            np.array([p[1] for p in quads]),
                            np.array([p[2] for p in quads]).reshape(n, 3, 3),
                            np.array([p[3] for p in quads]))


def tendon_lengths(ref: CableReference) -> np.ndarray:
    """MuJoCo's cable lengths (m) at the current state."""
    return np.array(ref.data.ten_length)


def simulate(ref: CableReference, state: SlungState, schedule, duration: float,
             sample_dt: float) -> np.ndarray:
    """Run from ``state`` under ``schedule(t) -> (f (n,), M (n, 3))`` (held over each
    ``sample_dt``, read at its start); returns the packed states (K + 1, D) at t = 0,
    sample_dt, ..."""
    sub, K = sampling(ref.model, duration, sample_dt)
    set_state(ref, state)
    out = np.empty((K + 1, ref.params.state_dim))
    out[0] = get_state(ref).data
    for k in range(K):
        set_inputs(ref, *schedule(k * sample_dt))
        mujoco.mj_step(ref.model, ref.data, nstep=sub)
        out[k + 1] = get_state(ref).data
    return out
