"""Which realism model costs a policy its success?

Evaluates one policy on the evaluation protocol with the ``realistic`` preset's models
switched on one family at a time, and with the full preset minus one family:

    python experiments/realism_ablation.py --run runs/NAME [--episodes 100] [--json FILE]
    python experiments/realism_ablation.py --geometric [...]

``--run``: a ``train.py`` run directory or an exported policy (``config.json``, ``model.zip``,
``vecnormalize.pkl``), evaluated on its own task and options (its own realism is replaced
by each variant's); ``--geometric``: the geometric controller (``agents.registry``, which
picks ``realistic_gains()`` where a model is on), at the preset's own timing
(``PRESET_TIMING``: 100 Hz, 2 substeps, where its one-step latencies are 10 ms). The families are ``FAMILIES`` below
(every field of ``RealismConfig`` that the preset sets belongs to exactly one).
Deterministic: the same command gives the same numbers.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "benchmarks"))
from machine import machine_info  # noqa: E402  (benchmarks/machine.py)
from slung_env.config import PRESET_TIMING, REALISM_PRESETS, EnvConfig, RealismConfig  # noqa: E402
from slung_env.evaluation import EVAL_SEED, evaluate  # noqa: E402

#: The preset's models by family (``RealismConfig`` field names).
FAMILIES = {
    "wind": ("wind_mean", "wind_direction_random", "turbulence_sigma", "turbulence_length",
             "turbulence_airspeed", "payload_drag", "rotor_drag", "push_rate",
             "push_impulse"),
    "randomisation": ("payload_mass_range", "payload_inertia_range", "com_offset_range",
                      "link_length_range", "quad_mass_range", "thrust_coeff_range"),
    "sensors": ("noise_position", "noise_velocity", "noise_attitude", "noise_rate",
                "noise_link", "noise_link_rate", "bias_position", "bias_velocity",
                "bias_attitude", "bias_rate", "bias_link", "bias_link_rate", "obs_latency"),
    "actuators": ("motor_tau", "motor_tau_range", "action_latency"),
}


def variants(base: EnvConfig) -> dict:
    """``{label: EnvConfig}``: no realism, the full preset, each family alone, and the
    preset without each family (``base``'s own realism is dropped)."""
    preset = REALISM_PRESETS["realistic"]
    missing = set(preset) - {f for fam in FAMILIES.values() for f in fam}
    if missing:
        raise RuntimeError(f"preset fields in no family: {sorted(missing)}")
    off = {f.name: f.default for f in dataclasses.fields(RealismConfig)}
    plain = base.replace(realism=RealismConfig())
    full = base.replace(preset="realistic")
    out = {"none": plain, "preset": full}
    for name, fields in FAMILIES.items():
        on = {f: preset[f] for f in fields if f in preset}
        out[f"{name} only"] = plain.replace(**on)
        out[f"preset without {name}"] = full.replace(**{f: off[f] for f in on})
    return {k: c.check() for k, c in out.items()}


def main(argv=None) -> int:
    results = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    who = ap.add_mutually_exclusive_group(required=True)
    who.add_argument("--run", help="a train.py run directory or exported policy")
    who.add_argument("--geometric", action="store_true")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=EVAL_SEED)
    ap.add_argument("--json", default=os.path.join(results, "realism_ablation_latest.json"))
    args = ap.parse_args(argv)
    if args.run:
        from agents.ppo import PPOPolicy

        with open(os.path.join(args.run, "config.json")) as fh:
            base = EnvConfig.from_dict(json.load(fh)["env"])
        policy = PPOPolicy.load(args.run)
        make = lambda cfg: policy  # noqa: E731
    else:
        from agents.registry import make_baseline

        base = EnvConfig(**PRESET_TIMING["realistic"])
        make = lambda cfg: make_baseline("geometric", cfg)  # noqa: E731
    rows = []
    for label, cfg in variants(base).items():
        t0 = time.perf_counter()
        r = evaluate(make(cfg), cfg, episodes=args.episodes, seed=args.seed)
        rows.append({"variant": label, "success_rate": r["success_rate"],
                     "mean_return": r["mean_return"],
                     "mean_survival_time": r["mean_survival_time"],
                     "mean_final_position_error": r["mean_final_position_error"],
                     "mean_final_tilt_deg": r["mean_final_tilt_deg"],
                     "terminations": r["terminations"], "seconds": time.perf_counter() - t0})
        print(f"{label:<28} success {r['success_rate']:>4.0%}  return {r['mean_return']:7.1f}  "
              f"survival {r['mean_survival_time']:5.2f} s  final error "
              f"{r['mean_final_position_error']:.3f} m  tilt {r['mean_final_tilt_deg']:.2f} deg",
              flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"policy": args.run or "geometric", "episodes": args.episodes,
                       "seed": args.seed, "families": FAMILIES, "machine": machine_info(),
                       "rows": rows}, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
