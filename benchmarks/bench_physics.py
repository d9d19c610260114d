"""Benchmark of the physics kernel: speed, compile / start-up time, accuracy of the default
step, agreement with the MuJoCo reference, and the slow physics tests.

Usage::

    python benchmarks/bench_physics.py [--json PATH] [--quick] [--no-mujoco] [--no-slow]

Prints a markdown report (machine, settings, tables, pass/fail against the targets).

* Speed: system-steps/s of one RK4 step with re-projection (``dynamics.step_packed``,
  default dt = 0.005 s, n = 3, paper example) at batch sizes 1, 64, 1024, 8192, 16384
  (best of several repeats, each long enough to time reliably); at B = 1 also the cost of
  a step inside one call (``substeps``), and the high-level ``dynamics.step`` (SlungState
  API). Targets: B = 1 <= 5 us/step; B in 1024..16384 >= 1,000,000 steps/s.
* Compile time: a fresh subprocess with an empty ``NUMBA_CACHE_DIR`` (import + first calls);
  start-up with a warm cache: a second fresh subprocess on the same cache dir.
* Accuracy: the default step (0.005 s) against a 16x finer reference (dt/16) over 5 s of a
  perturbed hover (constant hover thrusts, seeded perturbation of payload offset and
  velocity, link angles and quad tilts), as max errors of payload position (m), attitude
  (rad), link directions (rad).
* MuJoCo: the cases of ``tests/test_mujoco_reference.py`` (our dt = 1e-3 and 0.005 s).
* Slow tests: ``pytest -m slow`` on the physics test files (deselected from the unit suite).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from machine import machine_info  # noqa: E402  (benchmarks/machine.py: the script's own folder)

BATCHES = (1, 64, 1024, 8192, 16384)
N_QUADS = 3
TARGET_B1_US = 5.0
TARGET_BIG = 1_000_000.0
SLOW_TEST_FILES = ("tests/test_dynamics.py", "tests/test_params.py", "tests/test_mujoco_reference.py")


# ----------------------------------------------------------------------------- machine
# ----------------------------------------------------------------------------- speed
def _perturbed_hover(params, B, rng, scale=1.0):
    from scipy.spatial.transform import Rotation

    from slung_env.physics import dynamics as dyn

    s = dyn.SlungState.stack([dyn.hover_state(params)] * B)
    n = params.n
    s.x0[...] += 0.05 * scale * rng.normal(size=(B, 3))
    s.v0[...] += 0.05 * scale * rng.normal(size=(B, 3))
    s.R0[...] = Rotation.from_rotvec(0.05 * scale * rng.normal(size=(B, 3))).as_matrix()
    s.Omega0[...] = 0.05 * scale * rng.normal(size=(B, 3))
    # link angles: tilt e3 by a small random rotation; rates perpendicular to q
    tilt = Rotation.from_rotvec(0.05 * scale * rng.normal(size=(B * n, 3))).as_matrix()
    q = (tilt @ np.array([0.0, 0.0, 1.0])).reshape(B, n, 3)
    s.q[...] = q
    w = 0.05 * scale * rng.normal(size=(B, n, 3))
    s.omega[...] = w - np.sum(w * q, axis=-1, keepdims=True) * q
    s.R[...] = Rotation.from_rotvec(0.05 * scale * rng.normal(size=(B * n, 3))).as_matrix().reshape(B, n, 3, 3)
    s.Omega[...] = 0.05 * scale * rng.normal(size=(B, n, 3))
    return s


def _time(fn, min_time, repeats):
    """Best and median seconds per call of fn() over `repeats` runs of >= min_time each."""
    fn()
    t0 = time.perf_counter()
    fn()
    one = max(time.perf_counter() - t0, 1e-7)
    calls = max(1, int(math.ceil(min_time / one)))
    per = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        per.append((time.perf_counter() - t0) / calls)
    return min(per), float(np.median(per)), calls


def bench_speed(quick=False) -> dict:
    from slung_env.physics import dynamics as dyn
    from slung_env.params import SystemParams

    p = SystemParams.paper_example(N_QUADS)
    dt = dyn.DEFAULT_DT
    rng = np.random.default_rng(0)
    f = dyn.hover_thrusts(p)
    min_time = 0.1 if quick else 0.25
    repeats = 3 if quick else 11
    rows = []
    pmb = dyn.PARALLEL_MIN_BATCH
    cases = [(B, False) for B in BATCHES] + [(B, True) for B in BATCHES if B >= pmb]
    for B, force_serial in cases:
        s0 = _perturbed_hover(p, B, rng)
        S = s0.data.copy()
        U = np.zeros((B, p.n, 4))
        U[..., 0] = f
        path = "parallel" if B >= pmb and not force_serial else "serial"

        def run(S=S, U=U):
            dyn.step_packed(p, S, U, dt)

        # step_packed reads dynamics.PARALLEL_MIN_BATCH at call time: raise it to force serial
        dyn.PARALLEL_MIN_BATCH = 1 << 62 if force_serial else pmb
        try:
            best, med, calls = _time(run, min_time, repeats)
        finally:
            dyn.PARALLEL_MIN_BATCH = pmb
        rows.append({"api": "step_packed" + (" (serial forced)" if force_serial else ""), "B": B,
                     "substeps": 1, "path": path,
                     "s_per_call_best": best, "s_per_call_median": med, "calls": calls,
                     "steps_per_s": B / best, "us_per_step": best / B * 1e6,
                     "steps_per_s_median": B / med})
        assert np.all(np.isfinite(S))
    # B = 1, many steps in one call (kernel cost without the Python call)
    s0 = _perturbed_hover(p, 1, rng)
    S = s0.data.copy()
    U = np.zeros((1, p.n, 4))
    U[..., 0] = f
    K = 1000
    best, med, calls = _time(lambda: dyn.step_packed(p, S, U, dt, K), min_time, repeats)
    rows.append({"api": "step_packed", "B": 1, "substeps": K, "path": "serial",
                 "s_per_call_best": best, "s_per_call_median": med, "calls": calls,
                 "steps_per_s": K / best, "us_per_step": best / K * 1e6, "steps_per_s_median": K / med})
    # high-level API at B = 1
    st = _perturbed_hover(p, 1, rng)[0].copy()
    M = np.zeros((p.n, 3))
    holder = [st]

    def run_api():
        holder[0] = dyn.step(p, holder[0], f, M, dt)

    best, med, calls = _time(run_api, min_time, repeats)
    rows.append({"api": "step (SlungState)", "B": 1, "substeps": 1, "path": "serial",
                 "s_per_call_best": best, "s_per_call_median": med, "calls": calls,
                 "steps_per_s": 1 / best, "us_per_step": best * 1e6, "steps_per_s_median": 1 / med})
    return {"n": N_QUADS, "dt": dt, "parallel_min_batch": dyn.PARALLEL_MIN_BATCH,
            "min_time_s": min_time, "repeats": repeats, "rows": rows}


# ----------------------------------------------------------------------------- compile time
_COMPILE_SNIPPET = r"""
import time, json
t0 = time.perf_counter()
import numpy as np
from slung_env.physics import dynamics as dyn
from slung_env.params import SystemParams
t_import = time.perf_counter() - t0
t1 = time.perf_counter()
p = SystemParams.paper_example(3)
s = dyn.hover_state(p)
U = np.zeros((1, 3, 4)); U[..., 0] = dyn.hover_thrusts(p)
t_setup = time.perf_counter() - t1
S = s.data[None].copy()
t1 = time.perf_counter(); dyn.step_packed(p, S, U, dyn.DEFAULT_DT); t_serial = time.perf_counter() - t1
B = dyn.PARALLEL_MIN_BATCH
SB = np.repeat(S, B, axis=0); UB = np.repeat(U, B, axis=0)
t1 = time.perf_counter(); dyn.step_packed(p, SB, UB, dyn.DEFAULT_DT); t_par = time.perf_counter() - t1
t1 = time.perf_counter()
dyn.derivatives(p, s, U[0, :, 0], np.zeros((3, 3))); dyn.tensions(p, s, U[0, :, 0]); dyn.energy(p, s)
dyn.quad_positions_velocities(p, s)
t_other = time.perf_counter() - t1
print(json.dumps({"import_s": t_import, "setup_params_hover_s": t_setup, "first_step_serial_s": t_serial,
                  "first_step_parallel_s": t_par, "first_derivs_tensions_energy_s": t_other,
                  "total_s": time.perf_counter() - t0}))
"""


def bench_compile() -> dict:
    out = {}
    with tempfile.TemporaryDirectory(prefix="numba_cache_") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONDONTWRITEBYTECODE="1")
        for label in ("cold (empty numba cache)", "warm (cached)"):
            t0 = time.perf_counter()
            r = subprocess.run([sys.executable, "-c", _COMPILE_SNIPPET], cwd=ROOT, env=env,
                               capture_output=True, text=True, check=True)
            res = json.loads(r.stdout.strip().splitlines()[-1])
            res["process_wall_s"] = time.perf_counter() - t0
            out[label] = res
        # where the import time goes (cumulative microseconds of a few modules)
        r = subprocess.run([sys.executable, "-X", "importtime", "-c", "import slung_env.physics.dynamics"],
                           cwd=ROOT, env=env, capture_output=True, text=True, check=True)
        cum = {}
        for line in r.stderr.splitlines():
            parts = [x.strip() for x in line.replace("import time:", "").split("|")]
            if len(parts) == 3 and parts[1].isdigit():
                cum[parts[2]] = int(parts[1]) * 1e-6
        out["import_breakdown_s"] = {k: cum[k] for k in ("slung_env", "torch", "numba", "scipy",
                                                          "slung_env.physics.kernel", "slung_env.physics.dynamics")
                                     if k in cum}
    return out


# ----------------------------------------------------------------------------- accuracy
def bench_accuracy(duration=5.0, seeds=8, refine=16) -> dict:
    from slung_env.physics import dynamics as dyn
    from slung_env.physics.dynamics import SlungState, rotation_angle, vector_angle
    from slung_env.params import SystemParams

    p = SystemParams.paper_example(N_QUADS)
    dt = dyn.DEFAULT_DT
    rng = np.random.default_rng(2024)
    s0 = _perturbed_hover(p, seeds, rng)
    U = np.zeros((seeds, p.n, 4))
    U[..., 0] = dyn.hover_thrusts(p)
    A = s0.data.copy()
    Bref = s0.data.copy()
    err = {"payload_position_m": 0.0, "payload_attitude_rad": 0.0, "link_direction_rad": 0.0,
           "quad_attitude_rad": 0.0}
    for _ in range(int(round(duration / dt))):
        dyn.step_packed(p, A, U, dt)
        dyn.step_packed(p, Bref, U, dt / refine, refine)
        a, b = SlungState.from_array(A), SlungState.from_array(Bref)
        err["payload_position_m"] = max(err["payload_position_m"], float(np.max(np.linalg.norm(a.x0 - b.x0, axis=-1))))
        err["payload_attitude_rad"] = max(err["payload_attitude_rad"], float(np.max(rotation_angle(a.R0, b.R0))))
        err["link_direction_rad"] = max(err["link_direction_rad"], float(np.max(vector_angle(a.q, b.q))))
        err["quad_attitude_rad"] = max(err["quad_attitude_rad"], float(np.max(rotation_angle(a.R, b.R))))
    b = SlungState.from_array(Bref)
    excursion = {"payload_offset_m": float(np.max(np.linalg.norm(b.x0 - s0.x0, axis=-1))),
                 "link_angle_from_vertical_rad": float(np.max(np.arccos(np.clip(b.q[..., 2], -1, 1))))}
    return {"n": N_QUADS, "dt": dt, "reference_dt": dt / refine, "duration_s": duration,
            "systems": seeds, "perturbation": "0.05 (m, m/s, rad, rad/s) x N(0,1) on payload "
            "offset, velocity, attitude, rate; link angles, link rates; quad tilts, quad rates",
            "max_error": err, "reference_excursion_at_end": excursion}


# ----------------------------------------------------------------------------- mujoco
def bench_mujoco() -> dict | None:
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return None
    from slung_env.physics import dynamics as dyn
    from slung_env.params import SystemParams
    from tests import mujoco_model as mm
    from tests import test_mujoco_reference as T

    rows = []
    for n, seed in T.CASES:
        p = SystemParams.paper_example(n) if seed == 0 else T.unequal_params(np.random.default_rng(99), n)
        t0 = time.perf_counter()
        s, f, M, mj, spin = T._compare(p, 1000 * n + seed)
        t_mj = time.perf_counter() - t0
        for dt in (1e-3, dyn.DEFAULT_DT):
            e = T.errors(T.ours(p, s, f, M, dt), mj)
            rows.append({"n": n, "seed": seed, "params": "paper" if seed == 0 else "unequal",
                         "dt": dt, "errors": e, "mujoco_s": t_mj})
    return {"duration_s": T.DURATION, "sample_s": T.SAMPLE, "mujoco_timestep": mm.TIMESTEP,
            "link_mass_kg": mm.LINK_MASS, "link_inertia": mm.LINK_INERTIA, "rows": rows}


# ----------------------------------------------------------------------------- slow tests
def run_slow_tests() -> dict:
    cmd = [sys.executable, "-m", "pytest", *SLOW_TEST_FILES, "-q", "-p", "no:cacheprovider",
           "-m", "slow"]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    tail = (r.stdout + r.stderr).strip().splitlines()
    return {"command": " ".join(cmd[1:]), "returncode": r.returncode,
            "summary": tail[-1] if tail else "", "wall_s": time.perf_counter() - t0}


# ----------------------------------------------------------------------------- report
def report(res: dict) -> str:
    m = res["machine"]
    L = ["# Physics kernel benchmark", ""]
    L += ["## Machine and settings", "",
          f"- CPU: {m['cpu']} ({m['logical_cpus']} logical CPUs, {m['usable_cpus']} available "
          f"to this process); numba threads: {m['numba_threads']} (layer: {m['numba_threading_layer']})",
          f"- Python {m['python']}, numpy {m['numpy']}, numba {m['numba']}, scipy {m['scipy']}, "
          f"mujoco {m['mujoco']}; {m['platform']}",
          f"- load average (1, 5, 15 min) at start: {', '.join(f'{x:.2f}' for x in m['load_average'])}"
          f"; at end: {', '.join(f'{x:.2f}' for x in m['load_average_end'])}",
          ""]
    sp = res["speed"]
    L += ["## Speed", "",
          f"One RK4 step with re-projection, n = {sp['n']}, dt = {sp['dt']} s, perturbed hover, "
          f"hover thrusts. Best of {sp['repeats']} repeats of >= {sp['min_time_s']} s each "
          f"(median in brackets). Parallel path for B >= {sp['parallel_min_batch']}.", "",
          "| API | B | steps per call | path | system-steps/s | us per system-step |",
          "|---|---:|---:|---|---:|---:|"]
    for r in sp["rows"]:
        L.append(f"| {r['api']} | {r['B']} | {r['substeps']} | {r['path']} | "
                 f"{r['steps_per_s']:,.0f} ({r['steps_per_s_median']:,.0f}) | {r['us_per_step']:.3f} |")
    L += ["", "Targets:", ""]
    for t in res["targets"]:
        L.append(f"- {t['name']}: measured {t['measured']} -> **{'PASS' if t['passed'] else 'FAIL'}**")
    L += ["", "## Compile and start-up time (fresh subprocesses)", "",
          "| numba cache | import slung_env.physics.dynamics (s) | paper_example + hover_thrusts (s) | "
          "first step_packed B=1 (s) | first parallel call (s) | "
          "first derivatives/tensions/energy (s) | in-process total (s) | process wall (s) |",
          "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for label, c in res["compile"].items():
        if label == "import_breakdown_s":
            continue
        L.append(f"| {label} | {c['import_s']:.2f} | {c['setup_params_hover_s']:.2f} | "
                 f"{c['first_step_serial_s']:.2f} | "
                 f"{c['first_step_parallel_s']:.2f} | {c['first_derivs_tensions_energy_s']:.2f} | "
                 f"{c['total_s']:.2f} | {c['process_wall_s']:.2f} |")
    br = res["compile"].get("import_breakdown_s", {})
    if br:
        L += ["", "Import time by module (cumulative, `python -X importtime -c 'import "
              "slung_env.physics.dynamics'`): " + ", ".join(f"{k} {v:.2f} s" for k, v in br.items()) + "."]
    a = res["accuracy"]
    L += ["", "## Accuracy of the default step", "",
          f"dt = {a['dt']} s against dt/16 = {a['reference_dt']} s, {a['duration_s']} s of perturbed "
          f"hover, {a['systems']} seeded systems, n = {a['n']}, constant hover thrusts. "
          f"Perturbation: {a['perturbation']}. Errors are maxima over time, systems and quads.", "",
          "| payload position (m) | payload attitude (rad) | link directions (rad) | quad attitudes (rad) |",
          "|---:|---:|---:|---:|",
          "| {payload_position_m:.2e} | {payload_attitude_rad:.2e} | {link_direction_rad:.2e} | "
          "{quad_attitude_rad:.2e} |".format(**a["max_error"]), "",
          f"(The motion is not trivial: after {a['duration_s']} s the reference is "
          f"{a['reference_excursion_at_end']['payload_offset_m']:.3f} m from its start and its links "
          f"are up to {a['reference_excursion_at_end']['link_angle_from_vertical_rad']:.3f} rad from "
          "vertical.)"]
    mj = res.get("mujoco")
    if mj:
        L += ["", "## Agreement with the MuJoCo reference", "",
              f"tests/test_mujoco_reference.py cases: random far-from-hover state, random constant "
              f"inputs, {mj['duration_s']} s, compared every {mj['sample_s']} s. MuJoCo: RK4 at "
              f"{mj['mujoco_timestep']} s, link mass {mj['link_mass_kg']} kg, link inertia "
              f"{mj['link_inertia']} kg m^2. Max errors: positions m, angles rad, rates m/s, rad/s.", "",
              "| n | params | our dt (s) | x0 | R0 | q_i | R_i | v0 | Omega0 | omega_i | Omega_i |",
              "|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in mj["rows"]:
            e = r["errors"]
            L.append(f"| {r['n']} | {r['params']} | {r['dt']:g} | " + " | ".join(
                f"{e[k]:.1e}" for k in ("x0", "R0", "q", "R", "v0", "Omega0", "omega", "Omega")) + " |")
    if res.get("slow_tests"):
        s = res["slow_tests"]
        L += ["", "## Slow tests", "", f"`python {s['command']}`: {s['summary']} "
              f"(exit {s['returncode']}, {s['wall_s']:.1f} s)"]
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    ap.add_argument("--quick", action="store_true", help="shorter timing runs")
    ap.add_argument("--no-mujoco", action="store_true", help="skip the MuJoCo agreement table")
    ap.add_argument("--no-slow", action="store_true", help="skip the slow tests")
    args = ap.parse_args(argv)

    import numba

    from slung_env.physics import dynamics as dyn

    res = {"command": " ".join([Path(sys.executable).name, *sys.argv])}
    res["machine"] = machine_info(("numpy", "numba", "scipy", "mujoco"))
    res["compile"] = bench_compile()      # first: before this process warms anything
    res["speed"] = bench_speed(args.quick)
    try:
        res["machine"]["numba_threading_layer"] = numba.threading_layer()
    except ValueError:
        pass
    rows = res["speed"]["rows"]
    b1 = next(r for r in rows if r["api"] == "step_packed" and r["B"] == 1 and r["substeps"] == 1)
    big = [r for r in rows if r["api"] == "step_packed" and 1024 <= r["B"] <= 16384]
    res["targets"] = [
        {"name": f"B = 1 <= {TARGET_B1_US} us/step (step_packed, one step per call)",
         "measured": f"{b1['us_per_step']:.2f} us", "passed": b1["us_per_step"] <= TARGET_B1_US},
        {"name": f"B = 1024..16384 >= {TARGET_BIG:,.0f} steps/s",
         "measured": ", ".join(f"B={r['B']}: {r['steps_per_s']:,.0f}" for r in big),
         "passed": all(r["steps_per_s"] >= TARGET_BIG for r in big)},
    ]
    res["accuracy"] = bench_accuracy()
    if not args.no_mujoco:
        res["mujoco"] = bench_mujoco()
    if not args.no_slow:
        res["slow_tests"] = run_slow_tests()
    res["machine"]["load_average_end"] = list(os.getloadavg())
    res["dynamics_default_dt"] = dyn.DEFAULT_DT
    print(report(res))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
