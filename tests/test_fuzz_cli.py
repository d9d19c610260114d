"""Fuzz tests of the command lines (``train.py``, ``train.py eval`` / ``export``,
``slung-size --table``): every probe ends in the tool's own refusal (exit status 2, a
message naming the flag or file and what is allowed) or a correct result, never a raw
traceback, a silent acceptance or a lost file. Refusals come before any training or
evaluation, so these run in a few seconds."""

from __future__ import annotations

import argparse
import hashlib
import math
import os
import shutil

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.training import flags as F
from agents.training.cli import _eval_parser, _train_parser, main
from slung_env.design.cli import main as size_main
from .examples import examples

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CENTRAL = os.path.join(ROOT, "agents", "pretrained", "central_n3")


def _refusal(capsys, argv) -> str:
    """stderr of ``main(argv)``, which must return status 2 (argparse's refusal)."""
    assert main(argv) == 2
    return capsys.readouterr().err


def _digest(directory) -> dict:
    """{name: sha256} of every file under ``directory`` (to see that nothing changed)."""
    out = {}
    for dirpath, _, files in os.walk(directory):
        for f in files:
            p = os.path.join(dirpath, f)
            with open(p, "rb") as fh:
                out[os.path.relpath(p, directory)] = hashlib.sha256(fh.read()).hexdigest()
    return out


@pytest.fixture
def run_dir(tmp_path):
    """A copy of the shipped central policy, as a run directory."""
    d = tmp_path / "run"
    shutil.copytree(CENTRAL, d)
    return d


# ------------------------------------------------------------------ train.py: the rows
@pytest.mark.parametrize("argv, message", [
    (["--gamma", "2"], "argument --gamma: must be a number in [0, 1] (discount factor), got '2'"),
    (["--gae-lambda", "2"], "argument --gae-lambda: must be a number in [0, 1]"),
    (["--clip-range", "-1"], "argument --clip-range: must be a number > 0"),
    (["--curriculum", "2"], "argument --curriculum: must be a number in [0, 1]"),
    (["--max-minutes", "-1"], "argument --max-minutes: must be a number >= 0"),
    (["--final-episodes", "0"], "argument --final-episodes: must be an integer >= 1"),
    (["--total-timesteps", "0"], "argument --total-timesteps: must be an integer >= 1"),
    (["--control-hz", "0"], "argument --control-hz: must be a number > 0"),
    (["--n-epochs", "0"], "argument --n-epochs: must be an integer >= 1"),
    (["--num-envs", "0"], "argument --num-envs: must be an integer >= 1"),
    (["--learning-rate", "nan"], "argument --learning-rate: must be a number in [0, 1]"),
    (["--net", "abc"], "argument --net: must be hidden layer sizes"),
    (["--net", "128,0"], "argument --net: must be hidden layer sizes"),
    (["--config", "/nonexistent/c.json"], "argument --config: no such file"),
    (["--seed", "-1"], "argument --seed: must be an integer in [0, 4294967295]"),
    (["--seed", "1.5"], "argument --seed: must be an integer"),
    (["--perturb-scale", "0"], "argument --perturb-scale: must be a number in (0, 1]"),
    (["--batch-size", "1"], "argument --batch-size: must be an integer >= 2"),
    (["--episode-seconds", "inf"], "argument --episode-seconds: must be a number > 0"),
    (["--device", "gpu"], "argument --device: must be a torch device"),
    (["--init-from", "/nonexistent/run"], "argument --init-from: no such directory"),
    (["--freeze-obs-norm"], "--freeze-obs-norm needs --init-from DIR"),
])
def test_train_flag_refusals_name_the_flag_and_range(capsys, argv, message):
    assert message in _refusal(capsys, argv)


def test_config_file_that_is_not_a_json_object_is_refused(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert f"argument --config: {bad}: not a readable JSON file" in _refusal(
        capsys, ["--config", str(bad)])
    bad.write_text("[1, 2]")
    assert "expected a JSON object of EnvConfig fields, got list" in _refusal(
        capsys, ["--config", str(bad)])


def test_out_that_is_a_file_or_the_init_from_dir_is_refused(tmp_path, run_dir, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert "argument --out: " in _refusal(capsys, ["--out", str(f)])
    before = _digest(run_dir)
    err = _refusal(capsys, ["--init-from", str(run_dir), "--out", str(run_dir)])
    assert "--out" in err and "would replace the policy it starts from" in err
    assert _digest(run_dir) == before
    stats = run_dir / "vecnormalize.pkl"
    stats.unlink()
    assert f"argument --init-from: {run_dir}: no vecnormalize.pkl" in _refusal(
        capsys, ["--init-from", str(run_dir)])


def _numeric_actions(parser):
    """The parser's actions whose ``type`` converts to a number."""
    return [a for a in parser._actions if a.option_strings and (
        a.type in (int, float) or isinstance(a.type, F.Number))]


@pytest.mark.parametrize("groups, parser", [(("train", "rllib"), _train_parser),
                                            (("eval",), _eval_parser)])
def test_every_numeric_flag_is_checked_from_the_table(groups, parser):
    """No numeric flag bypasses ``flags.NUMBERS``; every one of them refuses NaN,
    infinities, words and the values just outside its range, and accepts its ends
    (where closed) and a value inside."""
    ap = parser()
    actions = _numeric_actions(ap)
    table = {k: v for g in groups for k, v in F.NUMBERS[g].items()}
    assert sorted(a.option_strings[0] for a in actions) == sorted(table)
    for action in actions:
        spec = action.type
        assert spec is table[action.option_strings[0]]
        for text in ("nan", "inf", "-inf", "abc", ""):
            with pytest.raises(argparse.ArgumentTypeError, match="must be"):
                spec(text)
        step = 1 if spec.kind == "int" else 1e-9 * max(1.0, abs(spec.low))
        if math.isfinite(spec.low):
            with pytest.raises(argparse.ArgumentTypeError):
                spec(repr(spec.low - step) if spec.kind == "float" else str(int(spec.low) - 1))
            if not spec.low_open:
                assert spec(str(int(spec.low)) if spec.kind == "int" else repr(spec.low)) \
                    == spec.low
        if math.isfinite(spec.high):
            with pytest.raises(argparse.ArgumentTypeError):
                spec(str(int(spec.high) + 1) if spec.kind == "int" else repr(spec.high + 1e-6))
        inside = spec.low + 1 if math.isfinite(spec.low) else 0
        inside = min(inside, spec.high) if spec.kind == "int" else (
            inside if not math.isfinite(spec.high) else 0.5 * (spec.low + spec.high))
        assert spec(str(inside)) == inside


@settings(max_examples=examples(60), deadline=None)
@given(flag=st.sampled_from(sorted(F.NUMBERS["train"])),
       text=st.one_of(st.text(max_size=8), st.floats(allow_nan=True).map(repr),
                      st.integers(-10 ** 12, 10 ** 12).map(str)))
def test_fuzz_train_numbers_accept_in_range_or_refuse_by_name(flag, text):
    """Any text given to a numeric flag is either a finite value in its range or
    argparse's refusal naming the flag (exit 2), never another exception."""
    ap = _train_parser()
    ap.exit = _raise_exit                      # keep the refusal's message in the exception
    ap.print_usage = lambda *a, **k: None
    spec = F.NUMBERS["train"][flag]
    try:
        args = ap.parse_args([f"{flag}={text}"])
    except _Refused as exc:
        assert exc.code == 2 and f"argument {flag}: must be " in exc.message
        return
    value = getattr(args, flag.lstrip("-").replace("-", "_"))
    for v in value if isinstance(value, list) else [value]:     # nargs="+": --team-sizes
        assert math.isfinite(v) and spec.contains(v)
        assert isinstance(v, int) == (spec.kind == "int")


class _Refused(Exception):
    def __init__(self, code, message):
        super().__init__(message)
        self.code, self.message = code, message or ""


def _raise_exit(status=0, message=None):
    raise _Refused(status, message)


# ------------------------------------------------------------------ export: nothing lost
@pytest.mark.parametrize("dst", ["{run}", "{run}/sub", "{tmp}"])
def test_export_onto_itself_or_nested_is_refused_and_the_model_intact(tmp_path, run_dir, capsys,
                                                                       dst):
    before = _digest(tmp_path)
    dst = dst.format(run=run_dir, tmp=tmp_path)
    assert main(["export", str(run_dir), dst]) == 2
    assert "must be separate directories (neither inside the other)" in capsys.readouterr().err
    assert _digest(tmp_path) == before and not os.path.exists(os.path.join(str(run_dir), "sub"))
    assert sorted(os.listdir(tmp_path)) == ["run"]           # no staging debris


@pytest.mark.parametrize("missing", ["model.zip", "vecnormalize.pkl", "config.json"])
def test_export_of_a_dir_lacking_a_policy_file_is_refused_by_name(tmp_path, run_dir, capsys,
                                                                   missing):
    (run_dir / missing).unlink()
    assert main(["export", str(run_dir), str(tmp_path / "out")]) == 2
    assert f"{run_dir}: no {missing}" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_export_refuses_a_foreign_dst_and_a_corrupt_model_without_debris(tmp_path, run_dir,
                                                                           capsys):
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    assert main(["export", str(run_dir), str(other)]) == 2
    assert "not an exported policy (no model.zip)" in capsys.readouterr().err
    assert os.listdir(other) == ["notes.txt"]
    (tmp_path / "afile").write_text("x")
    assert main(["export", str(run_dir), str(tmp_path / "afile")]) == 2
    assert "exists and is not a directory" in capsys.readouterr().err
    (run_dir / "model.zip").write_bytes(b"PK\x03\x04 truncated")
    assert main(["export", str(run_dir), str(tmp_path / "new")]) == 2
    assert "could not be exported" in capsys.readouterr().err
    assert sorted(os.listdir(tmp_path)) == ["afile", "other", "run"]


def test_export_replaces_an_earlier_export_as_a_whole(tmp_path, run_dir, capsys):
    dst = tmp_path / "shipped"
    assert main(["export", str(run_dir), str(dst)]) == 0
    first = _digest(dst)
    assert set(first) >= {"model.zip", "vecnormalize.pkl", "config.json", "eval.json"}
    (run_dir / "eval.json").unlink()                  # the new run has no evaluation
    assert main(["export", str(run_dir), str(dst)]) == 0
    assert "eval.json" not in os.listdir(dst)         # no stale record beside the new model
    assert _digest(dst)["model.zip"] == first["model.zip"]
    assert not [f for f in os.listdir(tmp_path) if f.startswith(".")]


# ------------------------------------------------------------------ eval: refused before it runs
@pytest.mark.parametrize("edit, message", [
    (lambda d: (d / "vecnormalize.pkl").unlink(), "{d}: no vecnormalize.pkl"),
    (lambda d: (d / "model.zip").unlink(), "{d}: no model.zip"),
    (lambda d: (d / "config.json").unlink(), "{d}: no config.json"),
    (lambda d: (d / "config.json").write_text("{"), "{d}/config.json: not a readable JSON"),
    (lambda d: (d / "config.json").write_text('{"env": {}}'),
     "{d}/config.json: 'mode' must be one of ('shared', 'central', 'mappo'), it has none"),
    (lambda d: (d / "config.json").write_text('{"mode": "central"}'),
     "{d}/config.json: no valid 'env' record"),
    (lambda d: (d / "config.json").write_text('{"mode": "solo", "env": {}}'),
     "'mode' must be one of ('shared', 'central', 'mappo'), got 'solo'"),
])
def test_eval_of_an_incomplete_run_dir_is_refused_by_name(run_dir, capsys, edit, message):
    edit(run_dir)
    before = _digest(run_dir)
    assert main(["eval", str(run_dir), "--episodes", "1", "--no-baselines"]) == 2
    out = capsys.readouterr()
    assert message.format(d=run_dir) in out.err and "wrote" not in out.out
    assert _digest(run_dir) == before


@pytest.mark.parametrize("argv, message", [
    (["--episodes", "0"], "argument --episodes: must be an integer >= 1"),
    (["--seed", "-1"], "argument --seed: must be an integer >= 0"),
    (["--task", "nosuch"], "--task nosuch: EnvConfig.task must be a registered task name"),
    (["--preset", "nosuch"], "--preset nosuch: EnvConfig.preset must be one of"),
    (["--json", "{d}"], "argument --json: '{d}' is a directory"),
    (["--json", "{d}/model.zip"], "argument --json: '{d}/model.zip' exists and is not a .json"),
    (["--json", "{d}/config.json"], "is a run's record"),
])
def test_eval_flag_refusals_come_before_the_evaluation(run_dir, capsys, argv, message):
    before = _digest(run_dir)
    argv = [a.format(d=run_dir) for a in argv]
    assert main(["eval", str(run_dir), "--no-baselines", *argv]) == 2
    out = capsys.readouterr()
    assert message.format(d=run_dir) in out.err and "wrote" not in out.out
    assert _digest(run_dir) == before


def test_eval_on_a_task_of_another_observation_size_names_both_sizes(run_dir, capsys):
    assert main(["eval", str(run_dir), "--task", "engine_out", "--episodes", "1",
                 "--no-baselines"]) == 2
    err = capsys.readouterr().err
    assert ("the policy takes observations of size 84 and gives actions of size 12; task "
            "'engine_out' (n = 3) has observations of size 87 and actions of size 12") in err


# ------------------------------------------------------------------ slung-size --table rows
SIZE_ARGS = ["--quad-mass", "0.5", "--payload-mass", "1"]


@pytest.mark.parametrize("text, line", [
    ("1O,0.10\n10,0.12\n", 1),             # a typo in the first row is not a header
    ("10,0.10,99\n", 1),                    # an extra column
    ("thrust,radius\n10\n", 2),             # a missing column
    ("abc,def\n10,0.1\n", 1),               # a header must name the columns
    ("10,0.1\nthrust,radius\n", 2),         # a header after the rows
    ("10,0.1\n-10,0.1\n", 2),               # a value out of range (size_swarm's check)
    ("10,nan\n", 1),
])
def test_size_table_refuses_malformed_rows_naming_the_line(tmp_path, capsys, text, line):
    csv = tmp_path / "rows.csv"
    csv.write_text(text)
    with pytest.raises(SystemExit) as exc:
        size_main(["--table", str(csv), *SIZE_ARGS])
    assert exc.value.code == 2
    assert f"rows.csv:{line}: " in capsys.readouterr().err


def test_size_table_takes_a_header_naming_the_columns(tmp_path, capsys):
    csv = tmp_path / "rows.csv"
    csv.write_text("# rows\nThrust (N), Radius (m)\n10,0.1\n\n14,0.18\n")
    assert size_main(["--table", str(csv), *SIZE_ARGS]) == 0
    rows = capsys.readouterr().out.splitlines()[2:]
    assert [r.split()[:2] for r in rows] == [["10", "0.1"], ["14", "0.18"]]
