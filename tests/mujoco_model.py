"""An independent MuJoCo reference model of the slung-payload system (test-only helper).

The model is built from a ``SystemParams`` as an MJCF string, in our inertial frame
(e3 DOWN: MuJoCo's world z axis is our e3, gravity ``(0, 0, +g)``):

* ``payload``: a free body of mass ``m0`` and inertia ``J0`` (centre of mass at its origin).
* ``link_i``: a child of the payload, attached by a ball joint at ``rho_i`` (payload frame).
  Its local -z axis points from the attachment point to the quad, so ``q_i = R_link e3``.
  MuJoCo cannot move a massless body, so the link carries a tiny mass ``link_mass``
  (kg) placed AT the attachment point, with a tiny isotropic inertia ``link_inertia``
  (kg m^2). This is the only modelling difference from our massless links; it perturbs the
  dynamics by O(link_mass / m0) and O(link_inertia / (m_i l_i^2)).
* ``quad_i``: a child of ``link_i`` at ``(0, 0, -l_i)`` in the link frame, attached by a ball
  joint at its centre of mass, mass ``m_i`` and inertia ``J_i``.
* Inputs: per quad a site at its centre of mass and four ``motor`` actuators with
  site transmission, gears in the quad BODY frame: thrust ``ctrl = f_i`` along ``-e3``
  (``u_i = -f_i R_i e3``) and the three body moments ``M_i``. Being actuators (not
  ``xfrc_applied``) they are re-evaluated at every RK4 stage with the current attitude.
* Options: RK4, no contacts, constraints, limits, springs, dampers, ctrl clamping; zero
  damping and armature: an ideal multibody. ``energy`` is enabled for sanity checks.

State mapping (both ways): see ``set_state`` / ``get_state``. Conventions checked in
``tests/test_mujoco_reference.py``: free-joint ``qvel[3:6]`` is the angular velocity in the
payload BODY frame; a ball joint's ``qvel`` is the child's angular velocity relative to
its parent, expressed in the CHILD frame; quaternions are ``(w, x, y, z)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from slung_env.physics.dynamics import SlungState
from slung_env.params import SystemParams

E3 = np.array([0.0, 0.0, 1.0])

#: Defaults: the link-mass perturbation (linear in link_mass, ~1e-8 here) is far below the 1e-4
#: agreement required; see the test module for the measured sensitivity.
LINK_MASS = 1e-10
LINK_INERTIA = 1e-12
TIMESTEP = 1e-4


def _fmt(a) -> str:
    return " ".join(repr(float(x)) for x in np.ravel(a))


def _fullinertia(J: np.ndarray) -> str:
    return _fmt([J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2]])


def header(name: str, params: SystemParams, timestep: float, flags: str) -> str:
    """The MJCF model's opening: compiler, options (RK4, gravity ``+g`` along z = our e3,
    contacts, constraints, limits, damping and ctrl clamping off; ``flags`` adds the
    ``<flag>`` attributes a model sets itself) and defaults (an ideal multibody)."""
    return f"""<mujoco model="{name}">
  <compiler angle="radian" inertiafromgeom="false" boundmass="0" boundinertia="0"
            balanceinertia="false" autolimits="true"/>
  <option timestep="{timestep!r}" integrator="RK4" gravity="0 0 {params.g!r}">
    <flag contact="disable" constraint="disable" equality="disable" limit="disable"
          frictionloss="disable" damper="disable" clampctrl="disable" {flags}/>
  </option>
  <default>
    <joint damping="0" armature="0" frictionloss="0" stiffness="0"/>
    <motor ctrllimited="false" forcelimited="false"/>
  </default>"""


def motors(i: int) -> str:
    """Quad i's four motors on its site, gears in the quad BODY frame: the thrust along -e3
    and the three body moments."""
    return f"""
    <motor name="f{i}" site="quad{i}" gear="0 0 -1 0 0 0"/>
    <motor name="M{i}x" site="quad{i}" gear="0 0 0 1 0 0"/>
    <motor name="M{i}y" site="quad{i}" gear="0 0 0 0 1 0"/>
    <motor name="M{i}z" site="quad{i}" gear="0 0 0 0 0 1"/>"""


def mjcf(params: SystemParams, link_mass: float = LINK_MASS, link_inertia: float = LINK_INERTIA,
         timestep: float = TIMESTEP) -> str:
    """The MJCF text of the reference model."""
    quads, acts = [], []
    for i in range(params.n):
        quads.append(f"""
      <body name="link{i}" pos="{_fmt(params.rho[i])}">
        <joint name="link{i}" type="ball"/>
        <inertial pos="0 0 0" mass="{link_mass!r}" diaginertia="{_fmt([link_inertia] * 3)}"/>
        <body name="quad{i}" pos="0 0 {-float(params.l[i])!r}">
          <joint name="quad{i}" type="ball"/>
          <inertial pos="0 0 0" mass="{float(params.m[i])!r}" fullinertia="{_fullinertia(params.J[i])}"/>
          <site name="quad{i}" pos="0 0 0"/>
        </body>
      </body>""")
        acts.append(motors(i))
    return f"""{header("slung_payload_reference", params, timestep, 'spring="disable" energy="enable"')}
  <worldbody>
    <body name="payload" pos="0 0 0">
      <freejoint name="payload"/>
      <inertial pos="0 0 0" mass="{params.m0!r}" fullinertia="{_fullinertia(params.J0)}"/>{''.join(quads)}
    </body>
  </worldbody>
  <actuator>{''.join(acts)}
  </actuator>
</mujoco>
"""


@dataclass
class Reference:
    """A compiled reference model with the addresses the mapping needs."""

    params: SystemParams
    model: mujoco.MjModel
    data: mujoco.MjData
    payload: int            # body id
    links: np.ndarray       # body ids
    quads: np.ndarray       # body ids
    link_qpos: np.ndarray   # qpos address of each link ball joint (4 numbers)
    link_qvel: np.ndarray   # qvel address (3 numbers)
    quad_qpos: np.ndarray
    quad_qvel: np.ndarray


def build(params: SystemParams, link_mass: float = LINK_MASS, link_inertia: float = LINK_INERTIA,
          timestep: float = TIMESTEP) -> Reference:
    model = mujoco.MjModel.from_xml_string(mjcf(params, link_mass, link_inertia, timestep))
    data = mujoco.MjData(model)
    body = lambda name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)  # noqa: E731
    joint = lambda name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)  # noqa: E731
    n = params.n
    lj = [joint(f"link{i}") for i in range(n)]
    qj = [joint(f"quad{i}") for i in range(n)]
    assert model.jnt_qposadr[joint("payload")] == 0 and model.jnt_dofadr[joint("payload")] == 0
    assert model.nu == 4 * n
    return Reference(params, model, data, body("payload"),
                     np.array([body(f"link{i}") for i in range(n)]),
                     np.array([body(f"quad{i}") for i in range(n)]),
                     model.jnt_qposadr[lj], model.jnt_dofadr[lj],
                     model.jnt_qposadr[qj], model.jnt_dofadr[qj])


# ----------------------------------------------------------------------------- rotations
def mat2quat(R: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).ravel())
    return q


def quat2mat(q: np.ndarray) -> np.ndarray:
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(q, dtype=np.float64) / np.linalg.norm(q))
    return R.reshape(3, 3)


def link_frame(q: np.ndarray) -> np.ndarray:
    """A rotation R with R e3 = q (the minimal rotation taking e3 to q)."""
    q = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    c = float(q[2])
    if c < -1.0 + 1e-12:                      # q = -e3: half turn about e1
        return np.diag([1.0, -1.0, -1.0])
    k = np.cross(E3, q)                       # sin(angle) * axis
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + K + K @ K / (1.0 + c)


# ----------------------------------------------------------------------------- mapping
def set_state(ref: Reference, state: SlungState) -> None:
    """Write an unbatched ``SlungState`` into ``ref.data`` (link spin about its axis = 0)."""
    d = ref.data
    R0 = np.array(state.R0)
    d.qpos[0:3] = state.x0
    d.qpos[3:7] = mat2quat(R0)
    d.qvel[0:3] = state.v0
    d.qvel[3:6] = state.Omega0
    w0 = R0 @ state.Omega0                    # payload angular velocity, inertial
    for i in range(ref.params.n):
        q, w, Ri, Om = state.q[i], state.omega[i], np.array(state.R[i]), state.Omega[i]
        Rl = link_frame(q)
        a, b = ref.link_qpos[i], ref.link_qvel[i]
        d.qpos[a:a + 4] = mat2quat(R0.T @ Rl)
        d.qvel[b:b + 3] = Rl.T @ (w - w0)     # link rate relative to payload, link frame
        a, b = ref.quad_qpos[i], ref.quad_qvel[i]
        d.qpos[a:a + 4] = mat2quat(Rl.T @ Ri)
        d.qvel[b:b + 3] = Om - Ri.T @ w       # quad rate relative to link, quad frame
    d.act[:] = 0.0
    mujoco.mj_forward(ref.model, d)


def get_state(ref: Reference):
    """Read ``ref.data`` back as ``(SlungState, link_spin (n,))``.

    ``omega_i`` is the part of the link's angular velocity perpendicular to ``q_i``;
    ``link_spin`` is the rest (the link's spin about its own axis, zero in our model).
    """
    d = ref.data
    n = ref.params.n
    R0 = quat2mat(d.qpos[3:7])
    Om0 = np.array(d.qvel[3:6])
    w0 = R0 @ Om0
    q = np.empty((n, 3))
    om = np.empty((n, 3))
    R = np.empty((n, 3, 3))
    Om = np.empty((n, 3))
    spin = np.empty(n)
    for i in range(n):
        a, b = ref.link_qpos[i], ref.link_qvel[i]
        Rl = R0 @ quat2mat(d.qpos[a:a + 4])
        wl = w0 + Rl @ d.qvel[b:b + 3]
        q[i] = Rl @ E3
        spin[i] = q[i] @ wl
        om[i] = wl - spin[i] * q[i]
        a, b = ref.quad_qpos[i], ref.quad_qvel[i]
        R[i] = Rl @ quat2mat(d.qpos[a:a + 4])
        Om[i] = R[i].T @ wl + d.qvel[b:b + 3]
    st = SlungState(np.array(d.qpos[0:3]), np.array(d.qvel[0:3]), R0, Om0, q, om, R, Om)
    return st, spin


def set_inputs(ref: Reference, f, M) -> None:
    f = np.asarray(f, dtype=np.float64)
    M = np.asarray(M, dtype=np.float64)
    ctrl = np.concatenate([f[:, None], M], axis=1)        # (n, 4): f, Mx, My, Mz
    ref.data.ctrl[:] = ctrl.ravel()


def energy(ref: Reference) -> float:
    """MuJoCo's total energy (potential + kinetic, J) of the current state."""
    mujoco.mj_forward(ref.model, ref.data)
    return float(ref.data.energy[0] + ref.data.energy[1])


def sampling(model: mujoco.MjModel, duration: float, sample_dt: float) -> tuple:
    """``(MuJoCo steps per sample, samples)`` of a run of ``duration`` (s) sampled every
    ``sample_dt`` (s), a multiple of the model's timestep (else ``ValueError``)."""
    h = model.opt.timestep
    sub = int(round(sample_dt / h))
    if abs(sub * h - sample_dt) > 1e-12 * sample_dt:
        raise ValueError("sample_dt must be a multiple of the MuJoCo timestep")
    return sub, int(round(duration / sample_dt))


def simulate(ref: Reference, state: SlungState, f, M, duration: float, sample_dt: float):
    """Run from ``state`` with constant inputs; sample every ``sample_dt`` (s).

    Returns ``(packed states (K+1, D), link spins (K+1, n))`` at t = 0, sample_dt, ...
    """
    sub, K = sampling(ref.model, duration, sample_dt)
    set_state(ref, state)
    set_inputs(ref, f, M)
    out = np.empty((K + 1, ref.params.state_dim))
    spins = np.empty((K + 1, ref.params.n))
    st, sp = get_state(ref)
    out[0], spins[0] = st.data, sp
    for k in range(K):
        mujoco.mj_step(ref.model, ref.data, nstep=sub)
        st, sp = get_state(ref)
        out[k + 1], spins[k + 1] = st.data, sp
    return out, spins
