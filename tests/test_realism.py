"""Realism options: each model against its definition, seeded and deterministic,
and the identity of the pipeline with the plain task when every model is off."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slung_env.actions import action_map_names
from slung_env.config import PRESET_TIMING, REALISM_PRESETS, EnvConfig, RealismConfig
from slung_env.tasks import make_task

SEEDS = [101, 202, 303, 404]


def _run(task, steps, policy=None, seeds=SEEDS, record=("S", "obs", "reward", "inputs")):
    task.reset(seeds=seeds[:task.B])
    out = {k: [getattr(task, k).copy()] for k in record if getattr(task, k) is not None}
    rng = np.random.default_rng(0)
    for _ in range(steps):
        a = (rng.uniform(-0.3, 0.3, (task.B, task.n, 4)) if policy is None
             else policy.act_task(task))
        task.step(a)
        for k in out:
            out[k].append(getattr(task, k).copy())
    return {k: np.array(v) for k, v in out.items()}


# ----------------------------------------------------------------------------- config
def test_off_by_default_and_preset_roundtrip():
    cfg = EnvConfig()
    assert not cfg.realism.active
    assert make_task(cfg, 2).realism is None
    r = EnvConfig.make(preset="realistic")
    assert r.realism.active and r.realism.preset == "realistic"
    for k, v in REALISM_PRESETS["realistic"].items():
        assert getattr(r, k) == (tuple(v) if isinstance(v, tuple) else v)
    assert EnvConfig.from_dict(r.to_dict()) == r
    old = cfg.to_dict()
    old.pop("realism")                          # a config saved without the realism group
    assert EnvConfig.from_dict(old) == cfg
    # flat keywords route to the group; a preset with an override; replace keeps it
    c = EnvConfig.make(preset="realistic", obs_latency=3, n=4)
    assert c.obs_latency == 3 and c.realism.noise_position == 0.001 and c.n == 4
    assert c.replace(w_position=3.0).realism == c.realism
    assert c.replace(preset="none").realism == RealismConfig()
    with pytest.raises(ValueError, match="preset"):
        EnvConfig.make(preset="bogus")


def test_a_preset_brings_the_timing_it_was_characterised_at():
    """``realistic``'s one-step latencies are 10 ms at its 100 Hz (PRESET_TIMING): a
    config built with the preset starts there; timing given beside it rules; replace()
    keeps the config's own timing (the rate its policy was trained at)."""
    assert PRESET_TIMING["realistic"] == {"control_hz": 100.0, "substeps": 2}
    r = EnvConfig.make(preset="realistic")
    assert (r.control_hz, r.substeps, r.physics_dt) == (100.0, 2, 0.005)
    assert (EnvConfig().control_hz, EnvConfig().substeps) == (25.0, 8)
    c = EnvConfig.make(preset="realistic", control_hz=50.0, substeps=4, episode_seconds=2.0)
    assert (c.control_hz, c.substeps, c.episode_seconds) == (50.0, 4, 2.0)
    d = EnvConfig(n=2).replace(preset="realistic")
    assert d.realism.active and (d.control_hz, d.substeps) == (25.0, 8)
    assert EnvConfig.from_dict(d.to_dict()) == d
    with pytest.raises(ValueError, match="payload_mass_range"):
        EnvConfig.make(payload_mass_range=1.5)
    with pytest.raises(ValueError, match=r"max_tilt must be a number in \(0, 1.2\]"):
        EnvConfig.make(action_mode="ctatt", max_tilt=1.6)
    with pytest.raises(ValueError, match="attitude_gain"):
        EnvConfig.make(attitude_gain=(8.0, 0.0, 4.0))


# ----------------------------------------------------------------------------- identity
@pytest.mark.parametrize("mode", ["normalized", "physical"])
def test_pipeline_with_every_model_off_is_bit_identical(mode):
    """``realism_force``: the whole pipeline runs (substeps one at a time, the sensor path
    with zero noise, the measured-state observation) and changes nothing, bit for bit."""
    plain = _run(make_task(num_envs=4, action_mode=mode), 120)
    forced_task = make_task(num_envs=4, action_mode=mode, realism_force=True)
    assert forced_task.realism is not None and forced_task.realism.per_substep
    forced = _run(forced_task, 120)
    for k in plain:
        np.testing.assert_array_equal(plain[k], forced[k], err_msg=k)


def test_zero_valued_options_change_nothing():
    """Zero wind with drag coefficients of zero, ranges of zero, zero noise, zero latency
    and zero lag are all OFF: the task is the plain one."""
    cfg = EnvConfig.make(wind_mean=(0.0, 0.0, 0.0), payload_drag=0.0, obs_latency=0,
                         action_latency=0, motor_tau=0.0, payload_mass_range=0.0)
    assert not cfg.realism.active and make_task(cfg, 1).realism is None


def test_randomisation_leaves_the_start_state_and_is_seeded():
    """Draws come from a child of each system's seed sequence: the start states are the
    plain task's; the same seeds give the same systems, whatever the batch."""
    plain = make_task(num_envs=4)
    plain.reset(seeds=SEEDS)
    t = make_task(num_envs=4, payload_mass_range=0.2, link_length_range=0.1)
    t.reset(seeds=SEEDS)
    np.testing.assert_array_equal(plain.S, t.S)
    u = make_task(num_envs=2, payload_mass_range=0.2, link_length_range=0.1)
    u.reset(seeds=SEEDS[2:])
    np.testing.assert_array_equal(t.P[2:], u.P)
    assert not np.array_equal(t.P[0], t.P[1])


def test_preset_is_deterministic_per_system():
    a = _run(make_task(num_envs=3, preset="realistic"), 60, seeds=[7, 8, 9])
    b = _run(make_task(num_envs=3, preset="realistic"), 60, seeds=[7, 8, 9])
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    # system with seed 8 alone: the same trajectory under the same actions is not
    # guaranteed (the random actions are per batch), so compare constant actions
    from agents.constant_thrust import ConstantThrustPolicy

    c = _run(make_task(num_envs=3, preset="realistic"), 60, ConstantThrustPolicy(), seeds=[7, 8, 9])
    d = _run(make_task(num_envs=1, preset="realistic"), 60, ConstantThrustPolicy(), seeds=[8])
    # the same random streams, and one compiled pass whose block (SIMD) and row paths give
    # the same bits: a system does not depend on the batch (3 systems: a padded block;
    # 1: the row path)
    np.testing.assert_array_equal(c["S"][:, 1], d["S"][:, 0])


# ----------------------------------------------------------------------------- wind
def test_dryden_spectra_match_the_model_psd():
    """Exactly discretised Dryden filters: Hann-windowed periodograms (32768 steps of
    0.05 s) averaged over 64
    seeded systems, in 8 log-spaced bands from 0.1 to 5 rad/s, within 12 % of the model
    PSD (and the variances within 10 % of sigma^2). Numpy only, no env."""
    from slung_env.realism.disturbances import Dryden

    from .realism_reference import dryden_step, psd

    B, N, dt, V = 64, 32768, 0.05, 3.0
    sigma, L = (1.0, 0.8, 0.5), (36.0, 36.0, 5.0)
    d = Dryden(sigma, L, V, dt, B)
    keys = np.arange(1, B + 1, dtype=np.uint64) * np.uint64(7919)
    d.reset(np.arange(B), keys)
    x = np.empty((N, B, 3))
    for k in range(N):
        x[k] = dryden_step(d, keys, np.full(B, k))
    w = np.hanning(N)
    X = np.fft.rfft((x - x.mean(axis=0)) * w[:, None, None], axis=0)
    P = (dt / (math.pi * N * np.mean(w ** 2))) * np.abs(X) ** 2      # one-sided, per rad/s
    om = 2.0 * math.pi * np.fft.rfftfreq(N, dt)
    P = P.mean(axis=1)
    edges = np.geomspace(0.1, 5.0, 9)
    ratios = []
    for j, axis in enumerate("uvw"):
        assert abs(np.var(x[..., j]) / sigma[j] ** 2 - 1.0) < 0.10
        for lo, hi in zip(edges[:-1], edges[1:]):
            m = (om >= lo) & (om < hi)
            ratio = P[m, j].mean() / psd(om[m], sigma[j], L[j], V, axis).mean()
            ratios.append(ratio)
            assert abs(ratio - 1.0) < 0.12, (axis, lo, hi, ratio)
    print("band PSD ratios", np.round(ratios, 3))


def test_payload_drag_against_its_definition():
    from slung_env.realism.disturbances import face_areas

    from .realism_reference import payload_drag

    A = face_areas((1.0, 0.8, 0.2))
    np.testing.assert_allclose(A, [0.16, 0.2, 0.8])
    R0 = np.eye(3)[None]
    F = payload_drag(R0, np.zeros((1, 3)), np.array([[3.0, 0.0, 0.0]]), 1.05, A, 1.225)
    np.testing.assert_allclose(F, [[0.5 * 1.225 * 1.05 * 0.16 * 9.0, 0.0, 0.0]], rtol=1e-14)


# ----------------------------------------------------------------------------- randomisation
def test_randomised_values_in_range_and_uniform():
    from slung_env.realism import randomization

    rc = RealismConfig(payload_mass_range=0.2, payload_inertia_range=0.1, com_offset_range=0.02,
                       link_length_range=0.1, quad_mass_range=0.1, thrust_coeff_range=0.05,
                       motor_tau=0.025, motor_tau_range=0.2)
    p = EnvConfig().system_params
    from slung_env.realism.disturbances import noise

    keys = np.arange(2000, dtype=np.uint64) * np.uint64(0x9E3779B97F4A7C15)
    u = noise.uniforms(keys, np.zeros(2000, np.int64), noise.RESET,
                       randomization.n_uniforms(p.n))
    d = randomization.draw_batch(rc, p, u)
    full = randomization.params_of(p, d, 0).to_system_params()   # valid as a SystemParams
    np.testing.assert_allclose(full.J0inv, np.linalg.inv(full.J0), rtol=1e-12)
    # the packed rows are the packed SystemParams of each system
    from slung_env.physics.dynamics import packed_params

    P = randomization.packed_rows(packed_params(p)[0], p, d)
    for j in (0, 7, 1999):
        np.testing.assert_allclose(
            P[j], packed_params(randomization.params_of(p, d, j).to_system_params())[0],
            rtol=1e-14, atol=0)
    checks = {
        "payload_mass": (d["m0"], p.m0, 0.2),
        "payload_inertia": (d["J0_scale"], 1.0, 0.1),
        "link_length": (d["l"].ravel(), p.l[0], 0.1),
        "quad_mass": (d["m"].ravel(), p.m[0], 0.1),
        "thrust_coeff": (d["thrust_coeff"].ravel(), 1.0, 0.05),
        "motor_tau": (d["motor_tau"].ravel(), 0.025, 0.2),
        "com": ((p.rho[0] - d["rho"][:, 0]).ravel() + 1.0, 1.0, 0.02),
    }
    for name, (v, nominal, r) in checks.items():
        lo, hi = nominal * (1 - r), nominal * (1 + r)
        if name == "com":
            lo, hi = 1.0 - r, 1.0 + r
        assert v.min() >= lo and v.max() <= hi, name
        h, _ = np.histogram(v, bins=10, range=(lo, hi))
        assert np.all(np.abs(h / h.mean() - 1.0) < 0.3), (name, h)


def test_hover_shares_follow_the_true_parameters():
    from slung_env.physics.dynamics import hover_thrusts

    t = make_task(num_envs=3, payload_mass_range=0.2, quad_mass_range=0.1)
    t.reset(seeds=SEEDS[:3])
    for b in range(3):
        p = t.realism.true_params(b)
        np.testing.assert_allclose(t.hover_f[b], hover_thrusts(p))
        assert t.P[b, 0] == p.m0 and t.P[b, 0] != t.params.m0
    assert t.params is t.config.system_params       # the nominal ones, for the baselines
    from slung_env.realism import true_params

    assert true_params(t, 1) is t.realism.true_params(1)
    plain = make_task(num_envs=1)
    assert true_params(plain, 0) is plain.params
    for b in range(3):           # the drawn values, by name: those of the true parameters
        drawn = t.realism.true_values(b)
        assert set(drawn) == {"payload_mass", "quad_mass"}
        p = t.realism.true_params(b)
        assert drawn["payload_mass"] == p.m0
        np.testing.assert_array_equal(drawn["quad_mass"], p.m)
    assert plain.realism is None or plain.realism.true_values(0) == {}


# ----------------------------------------------------------------------------- sensors
@pytest.mark.parametrize("k", [1, 3])
def test_observation_latency_shifts_the_stream_by_k(k):
    from agents.constant_thrust import ConstantThrustPolicy
    from slung_env import fields as F

    noisy = dict(noise_position=0.01, noise_attitude=0.01, noise_link=0.01, bias_rate=0.01)
    rec = ("S_measured", "obs", "S")
    a = _run(make_task(num_envs=2, **noisy), 30, ConstantThrustPolicy(), record=rec)
    b = _run(make_task(num_envs=2, obs_latency=k, **noisy), 30, ConstantThrustPolicy(), record=rec)
    np.testing.assert_array_equal(a["S"], b["S"])             # the physics is the same
    keep = np.ones(a["obs"].shape[-1], bool)
    o, size = F.OBS_FIELDS["last_action"]
    keep[o:o + size] = False                    # the last action is not delayed
    for t in range(31):
        src = max(t - k, 0)
        np.testing.assert_array_equal(b["S_measured"][t], a["S_measured"][src])
        np.testing.assert_array_equal(b["obs"][t][..., keep], a["obs"][src][..., keep])
    assert not np.array_equal(a["S_measured"], a["S"])         # the noise is there


def test_sensor_noise_statistics():
    from slung_env.realism import sensors

    from .realism_reference import measure, wrench, wrench_numpy

    rc = RealismConfig(noise_position=0.01, noise_velocity=0.02)
    t = make_task(num_envs=1)
    t.reset(seeds=[1])
    S = np.repeat(t.S, 4000, axis=0)
    keys = np.arange(4000, dtype=np.uint64)
    Sm = measure(S, t.n, rc, keys, np.zeros(4000, np.int64),
                 np.zeros((4000, sensors.noise_dim(t.n))))
    e = Sm - S
    np.testing.assert_allclose(e[:, 0:3].std(axis=0), 0.01, rtol=0.05)
    np.testing.assert_allclose(e[:, 3:6].std(axis=0), 0.02, rtol=0.05)
    assert np.all(e[:, 6:] == 0)


# ----------------------------------------------------------------------------- actuators
@pytest.mark.parametrize("k", [1, 2])
def test_action_latency_shifts_the_applied_commands_by_k(k):
    a = _run(make_task(num_envs=2), 12, record=("inputs",))
    b = _run(make_task(num_envs=2, action_latency=k), 12, record=("inputs",))
    hover = a["inputs"][0]
    for t in range(1, 13):                      # inputs[t]: applied during period t - 1
        ref = a["inputs"][t - k] if t - k >= 1 else hover
        np.testing.assert_array_equal(b["inputs"][t], ref)


def test_motor_lag_is_first_order():
    """A thrust step through the lag: f(t) = f_c + (f_0 - f_c) exp(-t / tau) at every
    physics step (the command is held)."""
    tau = 0.025
    t = make_task(num_envs=1, motor_tau=tau)
    t.reset(seeds=[0], perturb=False)
    f0 = t.inputs[0, 0, 0]
    a = np.zeros((1, t.n, 4))
    a[..., 0] = 0.5
    dt = t.config.physics_dt
    for j in range(1, 6):
        t.step(a)
        fc = f0 + 0.5 * (t.f_max[0, 0] - f0)
        expect = fc + (f0 - fc) * math.exp(-j * t.config.timing.substeps * dt / tau)
        assert abs(t.inputs[0, 0, 0] - expect) < 1e-12 * fc


# ----------------------------------------------------------------------------- action maps
def test_mixer_inverse_reproduces_f_and_M():
    from slung_env.actions.rotor_thrusts import inverse, mix, mixer_matrix

    cfg = EnvConfig()
    A = mixer_matrix(cfg.arm_length, cfg.yaw_coefficient)
    tmax = cfg.thrust_limit / 4
    rng = np.random.default_rng(0)
    T = rng.uniform(0.0, tmax, (10000, 4))
    u = mix(T, A)                                   # every (f, M) inside the limits
    np.testing.assert_allclose(inverse(u, A), T, rtol=0, atol=1e-12)
    assert np.max(np.abs(mix(inverse(u, A), A) - u)) < 1e-12
    # the moment limits follow from the geometry
    d = cfg.arm_length / math.sqrt(2)
    assert math.isclose(2 * d * tmax, cfg.moment_limits[0], rel_tol=1e-12)
    corner = mix(np.array([0.0, tmax, tmax, 0.0]), A)           # rotors 1 and 2: left side
    assert math.isclose(corner[1], 2 * d * tmax, rel_tol=1e-12)
    assert math.isclose(mix(np.array([tmax, tmax, 0, 0]), A)[3],
                        cfg.yaw_coefficient * cfg.thrust_limit / 2, rel_tol=1e-12)
    # the action map: a = 0 is the hover
    t = make_task(num_envs=1, action_mode="rotor_thrusts")
    t.reset(seeds=[0], perturb=False)
    t.apply_actions(np.zeros((1, t.n, 4)))
    np.testing.assert_allclose(t.inputs[0, :, 0], t.config.hover_thrusts, rtol=1e-14)
    np.testing.assert_allclose(t.inputs[0, :, 1:], 0.0, atol=1e-15)


def test_ctbr_rate_loop_settles_within_its_documented_time():
    """A roll-rate step of 0.2 rad/s (unsaturated): first order, time constant 1/K =
    25 ms; inside 2 % after 4/K = 0.1 s (plus one physics step), not before 3/K."""
    t = make_task(num_envs=1, action_mode="ctbr", control_hz=400.0, substeps=1)
    t.reset(seeds=[0], perturb=False)
    K = t.config.rate_gain[0]
    a = np.zeros((1, t.n, 4))
    a[..., 1] = 0.2 / t.config.max_body_rate[0]
    from slung_env import fields as F

    dt = t.config.physics_dt
    for j in range(1, 81):
        t.step(a)
        err = abs(F.quad_field(t.S, "Omega", t.n)[0, 0, 0] - 0.2) / 0.2
        if j * dt >= 4.0 / K + dt:
            assert err <= 0.02, (j, err)
        if j * dt <= 3.0 / K - dt:
            assert err > 0.02
    Om = F.quad_field(t.S, "Omega", t.n)[0]
    np.testing.assert_allclose(Om[:, 0], 0.2, rtol=1e-3)


def test_ctatt_setpoint_round_trip():
    """``setpoint_of`` inverts ``desired_attitude`` (R_d in SO(3)) inside the box, and the
    tilt's sign convention: a[1] > 0 leans the thrust towards +x."""
    from slung_env.actions.ctatt import desired_attitude, setpoint_of

    rng = np.random.default_rng(3)
    a = rng.uniform(-1, 1, (500, 3))
    Rd = desired_attitude(a[:, :2] * 0.35, a[:, 2] * math.pi)
    np.testing.assert_allclose(Rd @ np.swapaxes(Rd, 1, 2), np.broadcast_to(np.eye(3), Rd.shape),
                               atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(Rd), 1.0, atol=1e-14)
    np.testing.assert_allclose(setpoint_of(Rd, 0.35), a, atol=1e-12)
    thrust = -desired_attitude(np.array([[0.2, 0.0]]), np.array([1.0]))[0, :, 2]
    assert thrust[0] > 0 and abs(thrust[1]) < 1e-15 and thrust[2] < 0   # up is -e3
    np.testing.assert_allclose(desired_attitude(np.zeros((1, 2)), np.zeros(1))[0], np.eye(3))


def test_ctatt_compiled_loop_matches_its_numpy_definition():
    """``attitude_rates`` (compiled, what the task runs) equals ``reference_rates`` (numpy,
    from ``desired_attitude``) on random states and actions, box clipping and rate caps
    included, with tilted links (hover attitudes not I)."""
    from slung_env.actions.ctatt import attitude_rates, reference_rates

    t = make_task(num_envs=64, action_mode="ctatt", hover_link_tilt_deg=20.0)
    assert not np.allclose(t.action_map.hover_attitudes(t), np.eye(3))
    t.reset(seeds=range(64))
    rng = np.random.default_rng(5)
    for _ in range(3):
        t.step(rng.uniform(-1, 1, (64, t.n, 4)))
    A = rng.uniform(-1.5, 1.5, (64, t.n, 4))
    c = t.config
    Rh = t.action_map.hover_attitudes(t)
    ref = reference_rates(A, t.S, Rh, c.max_tilt, c.attitude_gain, c.max_body_rate)
    out = np.empty_like(ref)
    attitude_rates(A, t.S, Rh.reshape(-1, 9), c.max_tilt, np.asarray(c.attitude_gain),
                   np.asarray(c.max_body_rate), out)
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-13)
    assert np.any(np.abs(ref) == np.asarray(c.max_body_rate))      # some caps are hit


@pytest.mark.parametrize("axis, K, Ka", [(1, 40.0, 8.0), (3, 20.0, 4.0)])
def test_ctatt_attitude_loop_settles_within_its_documented_time(axis, K, Ka):
    """A tilt step (a[1] = 0.4) and a yaw step (a[3] = 0.02, small enough not to saturate
    the yaw moment): the quad's attitude follows the overdamped cascade s^2 + K s + K K_att;
    inside 2 % of the step after its settling time (0.40 s roll, 0.79 s yaw, plus three
    control periods for the attitude loop's sample and hold), not before 70 % of it. The
    quad's rotation does not feel the payload, so the loop is exact here."""
    t = make_task(num_envs=1, action_mode="ctatt")
    t.reset(seeds=[0], perturb=False)
    from slung_env import fields as F

    a = np.zeros((1, t.n, 4))
    a[..., axis] = 0.4 if axis == 1 else 0.02
    target = 0.4 * t.config.max_tilt if axis == 1 else 0.02 * math.pi
    d = math.sqrt(K * K - 4 * K * Ka)
    p1, p2 = (K - d) / 2, (K + d) / 2
    ts = np.linspace(0, 3, 30001)
    y = 1 - (p2 * np.exp(-p1 * ts) - p1 * np.exp(-p2 * ts)) / (p2 - p1)
    settle = ts[np.nonzero(np.abs(1 - y) > 0.02)[0][-1] + 1]
    dt = t.config.control_dt
    for j in range(1, 151):
        t.step(a)
        R = F.quad_field(t.S, "R", t.n)[0, 0].reshape(3, 3)
        ang = (math.atan2(-R[0, 2], R[2, 2]) if axis == 1     # thrust -R e3 towards +x
               else math.atan2(R[1, 0], R[0, 0]))
        err = abs(ang - target) / target
        if j * dt >= settle + 3 * dt:
            assert err <= 0.02, (j, err)
        if j * dt <= 0.7 * settle:
            assert err > 0.02, (j, err)


@pytest.mark.parametrize("mode", action_map_names())
@pytest.mark.parametrize("tilt", [0.0, 20.0])
def test_baselines_in_every_abstraction(mode, tilt):
    """Constant thrust holds the exact hover in every mode, with vertical and with tilted
    links; the geometric controller stabilises a perturbed hover in every mode."""
    from agents.constant_thrust import ConstantThrustPolicy
    from agents.geometric import GeometricController

    t = make_task(num_envs=2, action_mode=mode, hover_link_tilt_deg=tilt)
    t.reset(seeds=[1, 2], perturb=False)
    S0 = t.S.copy()
    for _ in range(100):
        t.step(ConstantThrustPolicy().act_task(t))
    np.testing.assert_allclose(t.S, S0, atol=1e-9)
    t.reset(seeds=[1, 2])
    g = GeometricController(t.config)
    for _ in range(500):
        term, _ = t.step(g.act_task(t))
        assert not term.any()
    assert np.all(np.linalg.norm(t.S[:, 0:3], axis=1) < 0.1)


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["normalized", "ctbr"])
def test_geometric_with_the_realistic_preset(mode):
    """The issue's bar on the evaluation protocol itself (100 episodes from seed 10000)."""
    from agents.registry import make_baseline
    from slung_env.evaluation import evaluate

    cfg = EnvConfig.make(preset="realistic", action_mode=mode)
    r = evaluate(make_baseline("geometric", cfg), cfg, episodes=100)
    assert r["success_rate"] >= 0.9, r


def test_pushes_are_poisson_with_the_set_impulse():
    """Per control step a push arrives with probability 1 - exp(-rate dt); it is a
    constant force of impulse / dt (random direction) over that control period."""
    from .realism_reference import push_force

    t = make_task(num_envs=4000, push_rate=5.0, push_impulse=0.3)
    t.reset(seeds=range(4000), perturb=False)
    hits = []
    for step in range(5):
        t.t[:] = step
        Fp = push_force(t.realism)
        mag = np.linalg.norm(Fp, axis=1)
        hit = mag > 0
        np.testing.assert_allclose(mag[hit] * t.config.control_dt, 0.3, rtol=1e-12)
        hits.append(hit.mean())
    p = -math.expm1(-5.0 * t.config.control_dt)
    assert abs(np.mean(hits) - p) < 4 * math.sqrt(p * (1 - p) / 20000)


def test_compiled_kernels_match_the_numpy_definitions():
    """``realism.kernels``: the sensor measurement equals its numpy reference
    (``realism_reference.measure``) and the wind/drag/push wrench equals the
    ``disturbances`` reference, to rounding."""
    from .realism_reference import measure, wrench, wrench_numpy

    t = make_task(num_envs=5, preset="realistic", obs_latency=0)
    t.reset(seeds=range(5))
    for _ in range(3):
        t.step(np.zeros((5, t.n, 4)))
    r = t.realism
    ref = measure(t.S, t.n, t.config.realism, r.keys, t.t, r.bias)
    np.testing.assert_allclose(t.S_measured, ref, rtol=0, atol=1e-13)
    ctr = t.t * t.config.timing.substeps
    x0 = r._x.copy()
    push = np.tile([[1.0, -2.0, 0.5]], (5, 1))
    W1 = wrench(r, None, push, ctr)
    w1 = r.wind.copy()
    r._x[:] = x0
    W2 = wrench_numpy(r, None, push, ctr)
    np.testing.assert_allclose(r.wind, w1, rtol=0, atol=1e-13)
    np.testing.assert_allclose(W1, W2, rtol=0, atol=1e-12)
    assert np.all(np.abs(W1[:, 0:3]) > 0) and np.any(W1[:, 6:9] != 0)


@pytest.mark.parametrize("mode, B", [("normalized", 10), ("ctbr", 11), ("physical", 11),
                                     ("ctatt", 10)])
def test_fused_physics_matches_the_numpy_reference(mode, B):
    """``Realism.physics_job`` (one compiled pass: blocks of 8 with a padded last block,
    or a 2-system row tail) against ``advance_reference`` (numpy + ``dynamics.advance``)
    over 40 steps with every per-substep model on: the same states, inputs and wrench to
    rounding."""
    from .realism_reference import advance_reference

    kw = dict(preset="realistic", push_rate=5.0, push_impulse=0.3)
    runs = []
    for reference in (False, True):
        t = make_task(num_envs=B, action_mode=mode, **kw)
        t.reset(seeds=range(B))
        rng = np.random.default_rng(0)
        out = []
        for _ in range(40):
            a = rng.uniform(-0.3, 0.3, (B, t.n, 4))
            if reference:
                t.apply_actions(a)
                t.before_physics()
                advance_reference(t.realism)
                t.t += 1
                t.update(None)
            else:
                t.step(a)
            out.append((t.S.copy(), t.inputs.copy(), t.realism.applied_wrench.copy(),
                        t.obs.copy()))
        runs.append(out)
    for (S, U, W, o), (S2, U2, W2, o2) in zip(*runs):
        np.testing.assert_allclose(S, S2, rtol=0, atol=1e-12)
        np.testing.assert_allclose(U, U2, rtol=0, atol=1e-11)
        np.testing.assert_allclose(W, W2, rtol=0, atol=1e-11)
        np.testing.assert_allclose(o, o2, rtol=0, atol=1e-5)
    assert np.any(runs[0][-1][2][:, 0:3] != 0)


def test_ziggurat_normals_are_standard_normal():
    """The counter-based ziggurat (``noise.normal_from``): 2M draws pass a
    Kolmogorov-Smirnov test, their moments and the tail beyond the base layer's R match
    N(0, 1); draws of other counters and streams are uncorrelated."""
    from scipy import stats

    from slung_env.realism.disturbances import noise

    keys = np.arange(20000, dtype=np.uint64)
    z = noise.normals(keys, np.zeros(20000, np.int64), noise.SENSOR, 100).ravel()
    assert stats.kstest(z, "norm").pvalue > 1e-3
    assert abs(z.mean()) < 5 / math.sqrt(z.size) and abs(z.var() - 1) < 5 * math.sqrt(2 / z.size)
    p_tail = 2 * stats.norm.sf(noise.ZIG_R)
    assert abs((np.abs(z) > noise.ZIG_R).mean() - p_tail) < 5 * math.sqrt(p_tail / z.size)
    assert abs((np.abs(z) > 2.0).mean() - 2 * stats.norm.sf(2.0)) < 5e-4
    z1 = noise.normals(keys, np.ones(20000, np.int64), noise.SENSOR, 100).ravel()
    zw = noise.normals(keys, np.zeros(20000, np.int64), noise.WIND, 100).ravel()
    assert abs(np.corrcoef(z, z1)[0, 1]) < 5 / math.sqrt(z.size)
    assert abs(np.corrcoef(z, zw)[0, 1]) < 5 / math.sqrt(z.size)


@pytest.mark.parametrize("n", [2, 4])
def test_preset_for_other_n_and_adapters(n):
    """The preset resets and steps for n = 2 (collinear attachments: the CoM offset stays
    on their line, so a level hover exists) and n = 4, and through the adapters."""
    from slung_env.physics.dynamics import hover_thrusts
    from slung_env.envs.parallel_env import parallel_env
    from slung_env.envs.vector import SB3SharedVecEnv

    t = make_task(num_envs=8, preset="realistic", n=n)
    t.reset(seeds=range(8))
    for b in range(8):
        np.testing.assert_allclose(t.hover_f[b], hover_thrusts(t.realism.true_params(b)),
                                   rtol=1e-12, atol=1e-12)
    t.step(np.zeros((8, n, 4)))
    env = parallel_env(preset="realistic", n=n, action_mode="ctbr")
    env.reset(seed=1)
    env.step({a: np.zeros(4, np.float32) for a in env.agents})
    v = SB3SharedVecEnv(2, preset="realistic", n=n)
    v.reset()
    v.step(np.zeros((v.num_envs,) + v.action_space.shape, np.float32))
