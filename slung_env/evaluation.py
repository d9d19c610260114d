"""The evaluation protocol: N seeded episodes of a task, all run as one batch.

Episode k starts from ``Task.reset`` with seed ``seed + k`` (the same start a
``parallel_env(task=...).reset(seed=seed + k)`` gives). Success: the episode is not
terminated before the time limit, and over its last ``window`` seconds (default 2 s) the
payload position error (from each system's ``task.target``, which a task may move) stays
below ``position_tol`` (0.1 m) and its tilt (angle of R0 e3 from e3) below ``tilt_tol_deg``
(5 degrees).
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from .config import EnvConfig
from .physics.dynamics import SlungState
from .tasks import make_task

#: The protocol's fixed default first seed.
EVAL_SEED = 10_000


def evaluate(policy, config: EnvConfig, episodes: int = 100, seed: int = EVAL_SEED,
             window: float = 2.0, position_tol: float = 0.1, tilt_tol_deg: float = 5.0,
             task: str | None = None) -> dict:
    """Run ``episodes`` seeded episodes of ``policy`` (an ``agents.Policy``) on ``task``
    (default: ``config.task``); return metrics.

    Metrics: ``success_rate`` in [0, 1], ``mean_return`` / ``std_return`` (sum of rewards),
    ``mean_final_position_error`` (m), ``mean_final_tilt_deg``, ``mean_final_yaw_deg``
    (the quads' mean |yaw - target heading|, ``quad_yaw_deviation_deg``), ``mean_survival_time`` (s),
    ``terminations`` (reason -> count), ``peak_tension`` (N, the largest link tension of any
    episode before it ended), ``max_tilt_deg`` (the largest payload tilt), and the protocol's
    settings. A task may define
    its own success and add metrics (``evaluation_metrics``, see ``_task_metrics``):
    ``engine_out`` (``survival_rate``, ``lp_feasible_rate``, ``held_rate``,
    ``max_settled_tilt_deg``), ``track``
    (``rms_position_error``, ``max_position_error``).
    """
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    task = make_task(config, int(episodes), **({} if task is None else {"task": task}))
    config = task.config
    B, T = task.B, config.max_steps
    task.reset(seeds=[seed + k for k in range(B)])
    policy.reset(task)
    st = SlungState.from_array(task.S)
    last = max(1, int(round(window * config.control_hz)))
    alive = np.ones(B, dtype=bool)
    steps = np.zeros(B, dtype=np.int64)
    ret = np.zeros(B)
    reason = np.zeros(B, dtype=np.int64)
    in_window_ok = np.ones(B, dtype=bool)
    pos_err = np.linalg.norm(st.x0 - task.target, axis=1)
    tilt = np.degrees(np.arccos(np.clip(st.R0[:, 2, 2], -1.0, 1.0)))
    yaw = quad_yaw_deviation_deg(st.R, _target_yaw(task))
    task_metrics = getattr(task, "evaluation_metrics", None)
    err_hist = np.full((T, B), np.nan) if task_metrics is not None else None
    tilt_hist = np.full((T, B), np.nan) if task_metrics is not None else None
    peak_T = np.zeros(B)
    max_tilt = tilt.copy()
    for t in range(T):
        terminated, _ = task.step(policy.act_task(task))
        peak_T[alive] = np.maximum(peak_T[alive], np.max(task.tensions[alive], axis=1))
        ret[alive] += task.reward[alive]
        steps[alive] += 1
        finite = (np.isfinite(st.x0).all(axis=1) & np.isfinite(st.v0).all(axis=1)
                  & np.isfinite(st.R0).all(axis=(1, 2)))
        now_err = np.linalg.norm(st.x0 - task.target, axis=1)
        now_tilt = np.degrees(np.arccos(np.clip(st.R0[:, 2, 2], -1.0, 1.0)))
        upd = alive & finite
        pos_err[upd], tilt[upd] = now_err[upd], now_tilt[upd]
        max_tilt[upd] = np.maximum(max_tilt[upd], tilt[upd])
        if upd.any():
            yaw[upd] = quad_yaw_deviation_deg(st.R[upd], _target_yaw(task)[upd])
        if err_hist is not None:
            err_hist[t, alive] = pos_err[alive]
            tilt_hist[t, alive] = tilt[alive]
        if t >= T - last:
            in_window_ok &= ~alive | ((pos_err < position_tol) & (tilt < tilt_tol_deg))
        ended = alive & terminated
        reason[ended] = task.code[ended]
        alive &= ~terminated
    success = (reason == 0) & in_window_ok
    extra = {}
    if task_metrics is not None:
        success, extra = _task_metrics(task_metrics, success, reason, err_hist, tilt_hist,
                                       steps)
    counts = Counter(task.REASONS[r] if r else "time_limit" for r in reason)
    return {
        "task": config.task,
        "episodes": B,
        "seed": seed,
        "success_rate": float(np.mean(success)),
        "peak_tension": float(np.max(peak_T)),
        "max_tilt_deg": float(np.max(max_tilt)),
        "mean_return": float(np.mean(ret)),
        "std_return": float(np.std(ret)),
        "mean_final_position_error": float(np.mean(pos_err)),
        "mean_final_tilt_deg": float(np.mean(tilt)),
        "mean_final_yaw_deg": float(np.nanmean(yaw)),
        "mean_survival_time": float(np.mean(steps) / config.control_hz),
        "terminations": dict(sorted(counts.items())),
        "success_window_s": window,
        "position_tol_m": position_tol,
        "tilt_tol_deg": tilt_tol_deg,
        "max_return": float(T),
        **extra,
    }


def quad_yaw_deviation_deg(R: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """Mean over the quads of |yaw_i - psi| (degrees, in [0, 180]) per system: R (B, n, 3, 3)
    the quad attitudes (inertial), yaw_i = atan2(R_i[1, 0], R_i[0, 0]) the heading of the
    body x axis, psi (B,) the target heading (rad). NaN for a system with a non-finite R."""
    yaw_i = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    d = np.angle(np.exp(1j * (yaw_i - psi[:, None])))       # wrapped to (-pi, pi]
    return np.degrees(np.mean(np.abs(d), axis=1))


def _target_yaw(task) -> np.ndarray:
    """The heading (rad) each system's quads should hold: the task's yaw reference
    (``track``: ``ref_yaw``), else 0 (the target frame's axes)."""
    psi = getattr(task, "ref_yaw", None)
    return np.zeros(task.B) if psi is None else np.asarray(psi, dtype=np.float64)


def _task_metrics(hook, success, reason, err_hist, tilt_hist, steps):
    """A task's own success test and metrics: its optional ``evaluation_metrics(success,
    reason, position_error, payload_tilt_deg, alive_steps)`` returns ``(success (B,), {name:
    value})``, with ``position_error`` (T, B) the payload's error from ``task.target`` (m)
    and ``payload_tilt_deg`` (T, B) the angle of ``R0 e3`` from ``e3`` (degrees) per step
    (NaN after an episode ended). ``engine_out`` and ``track`` define one."""
    ok, extra = hook(success=success, reason=reason, position_error=err_hist,
                     payload_tilt_deg=tilt_hist, alive_steps=steps)
    return np.asarray(ok, dtype=bool), dict(extra)


def format_table(results: dict) -> str:
    """A plain-text table of ``{policy name: metrics}``."""
    head = (f"{'policy':<20} {'success':>8} {'return':>16} {'pos err (m)':>12} {'tilt (deg)':>11} "
            f"{'yaw (deg)':>10} {'survival (s)':>13}")
    rows = [head, "-" * len(head)]
    for name, m in results.items():
        rows.append(f"{name:<20} {m['success_rate']:>8.0%} {m['mean_return']:>8.1f} ± {m['std_return']:<6.1f} "
                    f"{m['mean_final_position_error']:>12.3f} {m['mean_final_tilt_deg']:>11.2f} "
                    f"{m.get('mean_final_yaw_deg', float('nan')):>10.1f} "
                    f"{m['mean_survival_time']:>13.2f}")
    rows += _task_metric_rows(results)
    return "\n".join(rows)


#: Task metrics ``format_table`` prints below the table, where a task reports them.
TASK_METRICS = (("rms_position_error", "RMS pos err (m)", ".3f"),
                ("max_position_error", "max pos err (m)", ".3f"),
                ("survival_rate", "no termination", ".0%"),
                ("held_rate", "held (any tilt)", ".0%"),
                ("lp_feasible_rate", "LP feasible", ".0%"))


def _task_metric_rows(results: dict) -> list:
    keys = [k for k in TASK_METRICS if any(k[0] in m for m in results.values())]
    if not keys:
        return []
    head = f"{'policy':<20} " + " ".join(f"{label:>16}" for _, label, _ in keys)
    rows = ["", head, "-" * len(head)]
    for name, m in results.items():
        cells = [format(m[k], fmt) if k in m else "-" for k, _, fmt in keys]
        rows.append(f"{name:<20} " + " ".join(f"{c:>16}" for c in cells))
    return rows


__all__ = ["EVAL_SEED", "evaluate", "format_table", "quad_yaw_deviation_deg"]
