"""The docs' tables of observations, actions, rewards, terminations and options, generated
from the code's own tables so they cannot drift from it.

Sources: ``slung_env.fields`` (the array layouts and, for the observation, the comments
beside ``OBS_FIELDS``), each task class (``observation_structure``,
``global_state_structure``, ``REWARD_TERMS``, ``REASONS``, ``Reward``, ``Options``), the
hover module's reward table (its docstring; the build fails if its terms and
``REWARD_TERMS`` disagree) and the action maps (``bounds()`` at the default config).

Used two ways:

* as an MkDocs hook (``hooks:`` in ``mkdocs.yml``): a page line ``<!-- gen:KIND TASK -->``
  is replaced by the table, KIND one of ``obs``, ``neighbors``, ``global``, ``actions``, ``reward``,
  ``reasons``, ``options``, ``dims``, ``reset``, ``termination``, ``failure_modes``, or
  ``policies`` (``<!-- gen:policies central_n3,shared_n3 -->``: the shipped policies' results
  from their records), ``throughput`` (their training time) or ``team_sizes`` (success
  against team size, ``experiments/team_sizes.py``'s record); ``<!-- gen:record PATH -->`` includes a run record
  (a Markdown report under ``experiments/results/``) with its headings demoted;
* from the command line, ``python tools/gen_tables.py hover`` prints a task's tables.

Importing a task module is cheap: numba compiles lazily, and nothing here runs a kernel.
"""

from __future__ import annotations

import dataclasses
import io
import os
import re
import sys
import tokenize

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

N_EXAMPLE = 3  # the layouts are shown for n = 3 quads, with the length formulas for any n

# Words for the names that have no comment in slung_env/fields.py (the task extras and
# the global state's per-quad block). A name missing here gets an empty description.
NOTES = {
    "relative_position": "other quad's position relative to own, `R0^T (x_j - x_i)`, m",
    "relative_velocity": "other quad's velocity relative to own, `R0^T (v_j - v_i)`, m/s",
    "reference.yaw": "current yaw reference `psi(t)`, rad",
    "reference[k].position": "future reference point `x_ref(t + k dt_ref) - x0`, inertial, m",
    "reference[k].yaw": "future yaw reference `psi(t + k dt_ref)`, rad",
    "own_health": "own health flag (1 healthy, 0 failed)",
    "others[k].health": "health flag of the k-th other quad",
    "health": "health flag per quad (1 healthy, 0 failed)",
    "reference": "the reference block, as in the observation",
    "quad[i].link": "link direction `q_i`, inertial",
    "quad[i].link_rate": "link angular velocity `omega_i`, inertial, rad/s",
    "quad[i].attitude": "attitude `R_i`, row-major",
    "quad[i].rate": "body rate `Omega_i`, quad body frame, rad/s",
    "quad[i].last_action": "last action, normalized",
    "payload_mass": "the payload's mass as the config gives it (nominal), kg",
    "payload_dims": "the payload's box `dims` as the config gives it, m",
    "team_size": "quads attached to the payload (a released quad leaves the team)",
    "neighbors[k].relative_position": "k-th nearest other attached quad's position relative "
                                      "to own, `R0^T (x_j - x_i)`, m",
    "neighbors[k].relative_velocity": "its velocity relative to own, `R0^T (v_j - v_i)`, m/s",
    "neighbors[k].present": "1 where slot k holds a quad; an empty slot is all zeros",
}
#: The neighbour slots the ``neighbors`` table shows (any K has the same rows per slot).
K_EXAMPLE = 2


def _task(name):
    from slung_env.tasks import task_class

    return task_class(name)


def field_comments() -> dict:
    """``name -> comment`` for the entries of ``fields.OBS_FIELDS`` (read from the source)."""
    import slung_env.fields as F

    out, current = {}, None
    with open(F.__file__) as fh:
        src = fh.read()
    toks = list(tokenize.generate_tokens(io.StringIO(src).readline))
    for tok in toks:
        if tok.type == tokenize.NAME and tok.string == "OBS_FIELDS" and tok.start[1] == 0:
            current = {}
        elif current is not None and tok.type == tokenize.STRING:
            key = tok.string.strip("\"'")
        elif current is not None and tok.type == tokenize.COMMENT:
            current[key] = tok.string.lstrip("# ").strip()
        elif current is not None and tok.type == tokenize.OP and tok.string == "}":
            out = current
            break
    return out


def _generic(name: str) -> str:
    return re.sub(r"\[\d+\]", lambda m: "[k]" if not name.startswith("quad") else "[i]", name)


def _leaves(structure: dict) -> list:
    """Entries that are not a union of others (``others``, ``reference``, ``health``)."""
    items = [(k, s.start, s.stop) for k, s in structure.items()]
    out = []
    for k, a, b in items:
        inner = [j for j, c, d in items if j != k and a <= c and d <= b and (c, d) != (a, b)]
        if not inner:
            out.append((k, a, b))
    return sorted(out, key=lambda r: r[1])


def _md(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _describe(name: str, comments: dict) -> str:
    g = _generic(name)
    base = g.split(".", 1)[1] if g.startswith("others[k].") and g != "others[k].health" else g
    text = comments.get(base) or NOTES.get(g) or NOTES.get(base, "")
    return text


def obs_table(task: str, n: int = N_EXAMPLE) -> str:
    C = _task(task)
    comments = field_comments()
    rows = [(f"`{k}`", f"{a}:{b}", b - a, _describe(k, comments))
            for k, a, b in _leaves(C.observation_structure(n))]
    return _md(["name", f"index (n = {n})", "size", "quantity"], rows)


def neighbors_table(task: str) -> str:
    """The observation with ``neighbors=K_EXAMPLE`` after the own part (the team block and
    the slots), the same for every n."""
    import slung_env.fields as F

    C = _task(task)
    structure = C.observation_structure(N_EXAMPLE, neighbors=K_EXAMPLE)
    rows = [(f"`{k}`", f"{a}:{b}", b - a, _describe(k, {}))
            for k, a, b in _leaves(structure) if a >= F.OBS_OWN_DIM]
    return _md(["name", f"index (K = {K_EXAMPLE}, any n)", "size", "quantity"], rows)


def global_table(task: str, n: int = N_EXAMPLE) -> str:
    C = _task(task)
    comments = field_comments()
    rows = []
    for k, a, b in _leaves(C.global_state_structure(n)):
        if k.startswith("quad[") and not k.startswith("quad[0]"):
            continue
        desc = _describe(k, comments) if not k.startswith("quad[") else \
            NOTES.get(_generic(k), "") + " (then quad 1, 2, ...)"
        rows.append((f"`{_generic(k) if k.startswith('quad[') else k}`", f"{a}:{b}", b - a,
                     desc))
    return _md(["name", f"index (n = {n})", "size", "quantity"], rows)


def dims(task: str) -> str:
    C = _task(task)
    rows = [(n, C.observation_dim(n), C.global_state_dim(n)) for n in (2, 3, 4, 6, 8)]
    return _md(["n", "observation (per quad)", "global state"], rows)


def rst_table(doc: str, first: str) -> list:
    """Rows of the RST simple table in ``doc`` whose header's first cell is ``first``: a
    list of lists of cell texts (continuation lines joined)."""
    lines = doc.splitlines()
    for i, line in enumerate(lines):
        cells = line.split()
        if cells and cells[0] == first and i > 0 and set(lines[i - 1].strip()) <= {"=", " "} \
                and lines[i - 1].strip():
            rule = lines[i - 1]
            break
    else:
        raise ValueError(f"no RST table headed {first!r}")
    spans = [(m.start(), m.end()) for m in re.finditer(r"=+", rule)]
    spans[-1] = (spans[-1][0], 10_000)
    rows, j = [], i + 2
    while j < len(lines) and not lines[j].strip().startswith("="):
        line = lines[j]
        cells = [line[a:b].strip() for a, b in spans]
        cut = spans[1][0]
        if len(line) > cut and line[cut - 1] != " " and line[:cut].strip():  # a wide first cell
            first, rest = line.strip().split(None, 1)
            last = line[spans[-1][0]:].strip() if len(spans) > 2 else ""
            middle = rest[: len(rest) - len(last)] if last and rest.endswith(last) else rest
            cells = [first, middle.strip()] + [""] * (len(spans) - 3) + ([last] if last else [])
            cells = cells[: len(spans)] + [""] * (len(spans) - len(cells))
        if cells[0]:
            rows.append(cells)
        elif rows:
            rows[-1] = [f"{x} {y}".strip() for x, y in zip(rows[-1], cells)]
        j += 1
    return rows


def _rst_inline(text: str) -> str:
    return text.replace("``", "`")


def reward_table(task: str) -> str:
    import slung_env.tasks.hover as H

    C = _task(task)
    doc = {r[0]: r[1] for r in rst_table(H.__doc__, "term")}
    if set(doc) != set(C.REWARD_TERMS):
        raise ValueError(f"slung_env.tasks.hover's reward table lists {sorted(doc)}, "
                         f"REWARD_TERMS of {task!r} are {sorted(C.REWARD_TERMS)}")
    defaults = {f.name: f.default for f in dataclasses.fields(C.Reward)}
    rows = []
    for i, term in enumerate(C.REWARD_TERMS):
        w = f"`w_{term}` = {defaults[f'w_{term}']:g}" if f"w_{term}" in defaults else "-"
        rows.append((i, f"`{term}`", _rst_inline(doc[term]), w))
    return _md(["column", "term", "cost (hover; the task's variant in the text)",
                "weight (default)"], rows)


def reasons_table(task: str) -> str:
    C = _task(task)
    rows = [(i, f"`{r}`") for i, r in enumerate(C.REASONS) if r]
    rows.append(("-", "`time_limit` (truncation, not termination)"))
    return _md(["code", "`info[\"reason\"]`"], rows)


def options_table(task: str) -> str:
    C = _task(task)
    rows = []
    for f in dataclasses.fields(C.Options):
        d = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        rows.append((f"`{f.name}`", f"`{d!r}`"))
    return _md(["option (flat keyword)", "default"], rows)


def actions_table(task: str | None = None) -> str:
    import slung_env.actions as A
    from slung_env.config import EnvConfig

    doc = {r[0].strip("`"): r[1] for r in rst_table(A.__doc__, "name")}
    cfg = EnvConfig()
    rows = []
    for name in A.action_map_names():
        lo, hi = A.action_map_class(name)(cfg).bounds()
        box = ", ".join(f"[{a:.4g}, {b:.4g}]" for a, b in zip(lo, hi))
        rows.append((f"`{name}`", _rst_inline(doc.get(name, "")), box))
    return _md(["`action_mode`", "action of one quad", "bounds per component (default "
                "config: n = 3, the paper's quads)"], rows)


def _config_table(cls) -> str:
    rows = [(f"`{f.name}`", f"`{f.default!r}`") for f in dataclasses.fields(cls)]
    return _md(["setting (flat keyword)", "default"], rows)


def reset_table(task: str | None = None) -> str:
    from slung_env.config import ResetConfig

    return _config_table(ResetConfig)


def termination_table(task: str | None = None) -> str:
    from slung_env.config import TerminationConfig

    return _config_table(TerminationConfig)


def failure_modes(task: str | None = None) -> str:
    import slung_env.tasks.engine_out as E

    rows = [(f"`{r[0].strip('`')}`", _rst_inline(r[1]))
            for r in rst_table(E.__doc__, "``failure_mode``")]
    return _md(["`failure_mode`", "what happens to the failed quad k"], rows)


def policies_table(names: str) -> str:
    """The shipped policies' results from their own records: for each
    ``agents/pretrained/NAME`` in the comma-separated ``names``, its ``eval.json`` (the
    evaluation protocol), ``config.json`` (the control rate it was trained and is evaluated
    at) and ``throughput.json`` (its training steps and wall time); then the baselines of
    the first one's ``eval.json`` (the same episodes)."""
    import json

    def load(name, f):
        with open(os.path.join(ROOT, "agents", "pretrained", name, f)) as fh:
            return json.load(fh)

    def cells(m, bold="**"):
        return [f"{bold}{100 * m['success_rate']:.0f} %{bold}",
                f"{m['mean_return']:.1f} ± {m['std_return']:.1f}",
                f"{m['mean_final_position_error']:.3f}", f"{m['mean_final_tilt_deg']:.2f}",
                f"{m['mean_final_yaw_deg']:.1f}", f"{m['mean_survival_time']:.2f}"]

    rows, first = [], None
    for name in names.split(","):
        ev, cfg, tp = load(name, "eval.json"), load(name, "config.json"), \
            load(name, "throughput.json")
        first = first or ev
        key = next(k for k in ev if k.startswith(("ppo_", "mappo")))
        env = cfg["env"]
        hz = env.get("timing", env)["control_hz"]       # grouped, or a flat older config
        rows.append([f"`{key}` (`agents/pretrained/{name}`)", f"{hz:g} Hz", *cells(ev[key]),
                     f"{tp['timesteps'] / 1e6:.1f} M in {tp['wall_s'] / 60:.0f} min"])
    for key in ("geometric", "constant_thrust"):
        if key in first:
            rows.append([f"`{key}`", "", *cells(first[key], ""), ""])
    header = ["policy", "control", "success", "return", "final pos. err (m)",
              "final tilt (deg)", "final quad yaw (deg)", "survival (s)", "training"]
    return _md(header, rows)


def throughput_table(names: str) -> str:
    """The shipped runs' training time and where it went, from their
    ``throughput.json`` (comma-separated ``agents/pretrained`` names)."""
    import json

    rows = []
    for name in names.split(","):
        with open(os.path.join(ROOT, "agents", "pretrained", name, "throughput.json")) as fh:
            t = json.load(fh)
        rows.append([f"`{name}`", f"{t['timesteps'] / 1e6:.1f} M ({t['system_steps'] / 1e6:.1f} M)",
                     f"{t['wall_s']:.0f} s", f"{t['steps_per_s']:,.0f} "
                     f"({t['system_steps_per_s']:,.0f} system steps/s)",
                     *(f"{100 * t[k]:.1f} %" for k in ("env_share", "collect_share",
                                                        "update_share", "validation_share")),
                     f"{t['loadavg_1min_at_end']:.1f}"])
    header = ["run", "timesteps (system steps)", "training", "overall steps/s",
              "env `step_wait`", "rollout collection", "PPO update", "validation",
              "load at the end"]
    return _md(header, rows)


def team_sizes_table(path: str | None = None) -> str:
    """Success against team size from ``experiments/team_sizes.py``'s record
    (``experiments/results/team_sizes/summary.json``): the policy, the geometric controller
    and the n-specific shipped policies on the same protocol episodes, the sizes the policy
    trained on marked; then its ``engine_out`` release rows, if any."""
    import json

    path = path or os.path.join("experiments", "results", "team_sizes", "summary.json")
    with open(os.path.join(ROOT, path)) as fh:
        s = json.load(fh)
    pct = lambda v: f"{100 * v:.0f} %"          # noqa: E731
    rows = []
    for r in s["hover"]:
        spec = ", ".join(f"{pct(v)} (`{k}`)" for k, v in r["n_specific"].items()) or "none shipped"
        other = {k: v for k, v in r["policy_terminations"].items() if k != "time_limit"}
        rows.append([r["n"], "trained on" if r["n"] in s["trained_on"] else "**unseen**",
                     f"**{pct(r['policy'])}**", pct(r["geometric"]), spec,
                     ", ".join(f"{k} {v}" for k, v in other.items()) or "-"])
    out = _md(["n", "in training", f"`{s['policy']}`", "geometric", "n-specific policy",
               "its terminations"], rows)
    if s.get("engine_out"):
        eo = [[r["n"], f"**{pct(r['policy'])}**", pct(r["geometric"]),
               ", ".join(f"{k} {v}" for k, v in r["policy_terminations"].items()
                         if k != "time_limit") or "-"] for r in s["engine_out"]]
        st = s["engine_out_settings"]
        out += (f"\n\n`engine_out`, `failure_mode={st['failure_mode']}`, "
                f"`max_thrust={st['max_thrust']:g}`:\n\n"
                + _md(["n", f"`{s['policy']}`", "geometric", "its terminations"], eo))
    return out


KINDS = {"obs": obs_table, "global": global_table, "neighbors": neighbors_table,
         "team_sizes": team_sizes_table, "reward": reward_table,
         "reasons": reasons_table, "options": options_table, "actions": actions_table,
         "dims": dims, "reset": reset_table, "termination": termination_table,
         "failure_modes": failure_modes, "policies": policies_table,
         "throughput": throughput_table}


def include_record(path: str, page_uri: str = "index.md") -> str:
    """A Markdown run record, its title dropped and its other headings demoted by one
    level. Its figures (served under ``results/`` by ``on_files``) are linked from the
    page; its links to other records become their repository paths."""
    with open(os.path.join(ROOT, path)) as fh:
        lines = fh.read().splitlines()
    base = os.path.dirname(path)
    up = "../" * page_uri.count("/")

    def link(m):
        text, target = m.group(1), m.group(2)
        if re.match(r"[a-z]+://", target) or target.startswith("#"):
            return m.group(0)
        repo = os.path.normpath(os.path.join(base, target))
        if repo.startswith("experiments/results/") and repo.endswith(".png"):
            return f"{text}]({up}results/{repo[len('experiments/results/'):]})"
        return f"`{repo}`"

    out = []
    for line in lines:
        if line.startswith("# "):
            continue
        line = "#" + line if line.startswith("#") else line
        out.append(re.sub(r"(!?\[[^\]]*)\]\(([^)\s]+)\)", link, line))
    return "\n".join(out)


_MARK = re.compile(r"^<!-- gen:(\w+) ?(\S*) -->$", re.M)


def expand(markdown: str, page_uri: str = "index.md") -> str:
    if ROOT not in sys.path:  # (mkdocstrings restores sys.path after collecting)
        sys.path.insert(0, ROOT)
    def sub(m):
        kind, arg = m.group(1), m.group(2)
        if kind == "record":
            return include_record(arg, page_uri)
        if kind not in KINDS:
            raise ValueError(f"unknown table kind {kind!r}")
        return KINDS[kind](arg or None)

    return _MARK.sub(sub, markdown)


# ------------------------------------------------------------------ the MkDocs hook
def on_page_markdown(markdown, page, config, files):
    return expand(markdown, page.file.src_uri)


def on_files(files, config):
    """Serve the run records' figures that pages include (``experiments/results/*/*.png``)
    under ``results/``."""
    from mkdocs.structure.files import File

    base = os.path.join(ROOT, "experiments", "results")
    for sub in sorted(os.listdir(base)):
        d = os.path.join(base, sub)
        if os.path.isdir(d):
            for name in sorted(os.listdir(d)):
                if name.endswith(".png"):
                    files.append(File.generated(config, f"results/{sub}/{name}",
                                                abs_src_path=os.path.join(d, name)))
    return files


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    for task in args or ["hover", "track", "engine_out"]:
        for kind, fn in KINDS.items():
            print(f"## {task}: {kind}\n\n{fn(task)}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
