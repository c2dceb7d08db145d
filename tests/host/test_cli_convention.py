"""The CLI convention of docs/cli.md, held for every sub-command found in the argparse tree:

- exit 0 on success, 1 on a runtime error, 2 on a usage error; an error is one line on stderr,
  never a traceback (NERVO_DEBUG=1 shows it), and no run hangs;
- values are checked when the command line is parsed (a generated sweep of bad values for
  every typed option), before any long work;
- per-action help, --json on every command, one spelling per option, NERVO_PORT and USB
  auto-detection of a board, negative numbers in lists;
- the hostile cases of docs/cli.md "What is refused", each a regression test.

The sweep and most cases run in this process (parse_args / main); a representative few run
`python -m nervo` in a subprocess with a timeout, as a user would.
"""
from __future__ import annotations

import argparse
import io
import json
import os
import subprocess
import sys
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from nervo.host import cli_args
from nervo.cli import build_parser, main
from nervo.host.errors import NervoError

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "docs" / "results"
QUAD_GAIT = RESULTS / "quadruped_xl330" / "best.gait"
LUXO_GAIT = RESULTS / "luxo2" / "best.gait"
TIMEOUT_S = 120


# --- the tree --------------------------------------------------------------------------------
def leaves(parser=None, path=()):
    """(command words, parser) of every sub-command that runs something."""
    parser = parser or build_parser()
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield list(path), parser
        return
    for a in subs:
        for name, q in a.choices.items():
            yield from leaves(q, (*path, name))


LEAVES = list(leaves())
LEAF_IDS = [" ".join(p) for p, _ in LEAVES]


def visible_options(parser):
    return [a for a in parser._actions if a.option_strings and a.help != argparse.SUPPRESS]


def run_main(argv, env=None, monkeypatch=None):
    """(exit code, stdout, stderr) of main(argv) in this process."""
    out, err = io.StringIO(), io.StringIO()
    if env and monkeypatch:
        for k, v in env.items():
            monkeypatch.setenv(k, v)
    with redirect_stdout(out), redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def run_nervo(argv, env=None, timeout=TIMEOUT_S):
    """(exit code, stdout, stderr) of `python -m nervo ARGV` in a subprocess."""
    e = dict(os.environ)
    e.pop("NERVO_DEBUG", None)
    e.update(env or {})
    r = subprocess.run([sys.executable, "-m", "nervo", *map(str, argv)], capture_output=True,
                       text=True, timeout=timeout, env=e, cwd=ROOT)
    return r.returncode, r.stdout, r.stderr


def assert_clean_error(code, err, codes=(1, 2), *, last_line_only=False, mentions=None):
    """A clean failure: exit code 1 or 2, no traceback, one error line naming the problem."""
    assert code in codes, (code, err)
    assert "Traceback" not in err, err
    assert "internal error" not in err, err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert lines, "no error message"
    if not last_line_only:
        assert len(lines) == 1, err
    line = lines[-1]
    assert line.startswith("nervo") and "error:" in line, err
    if mentions:
        assert mentions in line, (mentions, line)
    return line


# --- per-action help, --json, spellings, types -------------------------------------------------
@pytest.mark.parametrize("path", [p for p, _ in LEAVES], ids=LEAF_IDS)
def test_every_subcommand_has_its_own_help(path, monkeypatch):
    code, out, err = run_main([*path, "--help"])
    assert code == 0 and err == ""
    assert out.startswith(f"usage: nervo {' '.join(path)}")


def test_help_lists_only_the_actions_own_options():
    """No sub-command dispatches on a positional CHOICE with options that belong to one choice
    only (the old `robot ACTION` shared --seconds and --plot with `robot info`)."""
    for path, p in LEAVES:
        for pos in (a for a in p._actions if not a.option_strings and a.choices):
            for a in visible_options(p):
                for choice in pos.choices:
                    assert not (a.help or "").startswith(f"{choice}:"), (path, a.dest, choice)
            for g in p._action_groups:
                for choice in pos.choices:
                    assert not (g.title or "").startswith(f"{choice}:"), (path, g.title)
    code, out, _ = run_main(["robot", "info", "--help"])
    assert "--seconds" not in out and "--plot" not in out and "--port" in out
    code, out, _ = run_main(["robot", "telemetry", "--help"])
    assert "--seconds" in out and "--plot" in out
    code, out, _ = run_main(["servo-map", "get", "--help"])
    assert "--from-manifest" not in out


@pytest.mark.parametrize("path", [p for p, _ in LEAVES], ids=LEAF_IDS)
def test_every_subcommand_takes_json(path):
    parser = dict(zip(LEAF_IDS, (p for _, p in LEAVES)))[" ".join(path)]
    assert "--json" in {s for a in parser._actions for s in a.option_strings}


def test_one_spelling_per_option():
    """An option's destination has one visible spelling across the tree, and a baud is --baud
    (or --new-baud for the rate a servo is moved to); the old spellings still parse."""
    spellings: dict[str, set] = {}
    for _, p in LEAVES:
        for a in visible_options(p):
            spellings.setdefault(a.dest, set()).add(max(a.option_strings, key=len))
    assert {d: s for d, s in spellings.items() if len(s) > 1} == {}
    bauds = {s for d, ss in spellings.items() if "baud" in d for s in ss}
    assert bauds == {"--baud", "--new-baud"}
    p = build_parser()
    a = p.parse_args(["servo", "set-id", "--port", "x", "--id", "1", "--new-id", "2",
                      "--baud-rate", "57600"])
    assert a.baud == 57600
    a = p.parse_args(["servo", "set-baud", "--port", "x", "--id", "1", "--to", "57600"])
    assert a.new_baud == 57600 and a.baud == 1_000_000
    _, out, _ = run_main(["servo", "set-id", "--help"])
    assert "--baud-rate" not in out and "--baud" in out


def test_no_bare_int_or_float_option():
    """int and float accept nan, inf and negative values: every number option has a checked
    type (nervo.host.cli_args), unless it is limited to a few choices."""
    bare = [(path, a.dest) for path, p in LEAVES for a in p._actions
            if a.type in (int, float) and a.choices is None]
    assert bare == []


# --- the generated sweep of bad values ---------------------------------------------------------
def _valid_value(action, tmp: Path) -> str:
    t = action.type
    if action.choices:
        return str(list(action.choices)[0])
    if t is cli_args.float_list:
        return "1"
    if t is cli_args.int_list:
        return "1"
    if t is cli_args.size_wxh:
        return "32x32"
    name = getattr(t, "__name__", "")
    if name in ("output file",) or t is cli_args.output_file:
        return str(tmp / "out.png")
    if t is cli_args.output_dir:
        return str(tmp / "run")
    bounds = getattr(t, "bounds", None)
    if bounds is not None:
        lo, hi = bounds
        return str(lo if lo is not None and lo > 0 else 1)
    return "x"


def _bad_values(action, tmp: Path) -> list[str]:
    t = action.type
    bounds = getattr(t, "bounds", None)
    a_file = tmp / "a_file"
    a_file.write_text("x")
    if bounds is not None:
        lo, hi = bounds
        bad = ["abc", "", "nan", "inf", "-inf", "1e400"]
        if lo is not None:
            bad.append(repr(lo - 1) if isinstance(lo, int) else repr(lo - 1.0))
        if hi is not None:
            bad.append(repr(hi + 1) if isinstance(hi, int) else repr(hi * 2 + 1.0))
        if getattr(t, "__name__", "") == "number" and lo is not None and lo == 0.0:
            bad.append("-0.5")
        return bad
    if t is cli_args.size_wxh:
        return ["0x0", "x", "-1x5", "320", "100000x100000", "nanxnan"]
    if t in (cli_args.float_list, cli_args.int_list):
        return ["", "1,,2", "a,b", "1,nan" if t is cli_args.float_list else "1,2.5"]
    if t is cli_args.output_file or getattr(t, "__name__", "") == "output file":
        return [str(tmp), str(a_file / "x.png"), ""]
    if t is cli_args.output_dir:
        return [str(a_file), str(a_file / "sub"), ""]
    return []


def _sweep_cases():
    for path, p in LEAVES:
        for a in p._actions:
            if a.option_strings and a.type is not None and a.nargs in (None, 2) and \
                    a.help != argparse.SUPPRESS and a.type is not cli_args.board_port:
                yield path, p, a


SWEEP = list(_sweep_cases())


def _argv_with(path, parser, action, bad: str, tmp: Path) -> list[str]:
    argv = list(path)
    for a in parser._actions:
        if a is action or isinstance(a, argparse._HelpAction):
            continue
        if not a.option_strings:
            if a.nargs in (None, 1):
                argv.append(str(list(a.choices)[0]) if a.choices else "x")
        elif a.required:
            argv += [a.option_strings[0], _valid_value(a, tmp)]
    opt = max(action.option_strings, key=len)
    values = [bad] * (action.nargs if isinstance(action.nargs, int) else 1)
    return argv + [f"{opt}={values[0]}"] + values[1:] if len(values) == 1 else \
        argv + [opt, *values]


def test_sweep_of_bad_values_is_refused_at_parse_time(tmp_path, monkeypatch):
    """Every typed option of every sub-command, with values out of its range, not finite, not
    numbers, or paths that cannot be written: exit 2, one line naming the option, and the
    command itself never runs."""
    monkeypatch.setenv("NERVO_PORT", "/dev/null")
    monkeypatch.delenv("NERVO_DEBUG", raising=False)
    parser = build_parser()
    ran = []
    for path, p, _ in SWEEP:
        p.set_defaults(func=lambda args, path=path: ran.append(path) or 0)
    n = 0
    for path, p, action in SWEEP:
        for bad in _bad_values(action, tmp_path):
            argv = _argv_with(path, p, action, bad, tmp_path)
            err = io.StringIO()
            with redirect_stderr(err), redirect_stdout(io.StringIO()):
                with pytest.raises(SystemExit) as exc:
                    parser.parse_args(argv)
            opt = max(action.option_strings, key=len)
            assert exc.value.code == 2, argv
            lines = err.getvalue().strip().splitlines()
            assert len(lines) == 1 and opt in lines[0] and "error:" in lines[0], (argv, lines)
            n += 1
    assert ran == []
    assert n > 300   # every typed option of ~30 sub-commands, several values each


# --- exit codes and the top-level handler -------------------------------------------------------
def test_exit_codes_success_runtime_usage(tmp_path):
    assert run_main(["bodies", "--json"])[0] == 0
    code, _, err = run_main(["gp", "show", tmp_path / "missing.nvg", "--neuron", "0"])
    assert_clean_error(code, err, (1,), mentions="no such gait image")
    code, _, err = run_main(["gp", "show", LUXO_GAIT, "--neuron", "-1"])
    assert_clean_error(code, err, (2,), mentions="--neuron")
    code, _, err = run_main(["robot"])
    assert_clean_error(code, err, (2,))
    code, _, err = run_main(["no-such-command"])
    assert_clean_error(code, err, (2,))


def test_a_bug_is_one_line_and_its_traceback_under_nervo_debug(monkeypatch):
    from nervo.host.bodies import bodies_cli

    def boom(args):
        raise KeyError("bug")

    real = bodies_cli.add_parser

    def add_parser(sub):
        real(sub)
        sub.choices["bodies"].set_defaults(func=boom)

    monkeypatch.setattr(bodies_cli, "add_parser", add_parser)
    monkeypatch.delenv("NERVO_DEBUG", raising=False)
    code, _, err = run_main(["bodies"])
    assert code == 1 and len(err.strip().splitlines()) == 1
    assert "internal error: KeyError" in err and "NERVO_DEBUG=1" in err
    monkeypatch.setenv("NERVO_DEBUG", "1")
    with pytest.raises(KeyError):
        main(["bodies"])


def test_library_errors_are_nervo_errors():
    from nervo.host.errors import (DependencyError, DeviceError, InputError, NervoError,
                                   ResultError, UsageError)
    from nervo.host.cognitive.evolution import RunDirError
    from nervo.host.gait.gait_image import GaitImageError
    from nervo.host.robot.link import LinkTimeout, RemoteError
    from nervo.host.bodies.manifest import ManifestError

    for cls in (DependencyError, DeviceError, ResultError, ManifestError, GaitImageError,
                RunDirError, RemoteError, LinkTimeout):
        assert issubclass(cls, NervoError) and cls.exit_code == 1, cls
    assert issubclass(UsageError, NervoError) and UsageError.exit_code == 2
    assert issubclass(ManifestError, ValueError) and issubclass(InputError, ValueError)


def test_subprocess_usage_runtime_and_debug():
    code, _, err = run_nervo(["replay", LUXO_GAIT, "--fps", "0"])
    assert_clean_error(code, err, (2,), mentions="--fps")
    code, _, err = run_nervo(["gp", "show", "/nonexistent/x.gait", "--neuron", "0"])
    assert_clean_error(code, err, (1,))
    code, _, err = run_nervo(["gp", "show", "/nonexistent/x.gait", "--neuron", "0"],
                             env={"NERVO_DEBUG": "1"})
    assert code == 1 and "Traceback" in err and "InputError" in err


# --- negative numbers, ports -------------------------------------------------------------------
def test_lists_of_numbers_take_negative_values():
    code, out, err = run_main(["gp", "eval", "--genes", "0,1,0", "--terminals", "-1.4,0.5",
                               "--functions", "+", "--json"])
    assert code == 0, err
    assert json.loads(out)["value"] == pytest.approx(-0.9, abs=1e-4)
    code, out, _ = run_main(["gp", "eval", "--genes", "0,1,0", "--terminals", "-1,-2",
                             "--functions", "+", "--json"])
    assert code == 0 and json.loads(out)["value"] == pytest.approx(-3.0)


def _ports(*specs):
    return lambda: [SimpleNamespace(device=d, vid=v, pid=p) for d, v, p in specs]


def test_port_from_nervo_port_and_usb_ids(monkeypatch):
    import serial.tools.list_ports as lp

    p = build_parser()
    monkeypatch.setenv("NERVO_PORT", "/dev/ttyNERVO")
    assert p.parse_args(["robot", "info"]).port == "/dev/ttyNERVO"
    assert p.parse_args(["robot", "info", "--port", "/dev/other"]).port == "/dev/other"
    monkeypatch.delenv("NERVO_PORT")
    monkeypatch.setattr(lp, "comports", _ports(("/dev/ttyACM7", 0x2F5D, 0x2202),
                                               ("/dev/ttyUSB0", 0x0403, 0x6014)))
    assert p.parse_args(["upload", "g.gait"]).port == "/dev/ttyACM7"
    assert p.parse_args(["servo-map", "get"]).port == "/dev/ttyACM7"
    monkeypatch.setattr(lp, "comports", _ports(("/dev/ttyACM7", 0x2F5D, 0x2202),
                                               ("/dev/ttyACM8", 0x16C0, 0x0483)))
    code, _, err = run_main(["robot", "info"])
    line = assert_clean_error(code, err, (2,), mentions="several boards")
    assert "/dev/ttyACM7 (OpenRB-150)" in line and "/dev/ttyACM8 (Teensy)" in line
    monkeypatch.setattr(lp, "comports", _ports(("/dev/ttyUSB0", 0x0403, 0x6014)))
    code, _, err = run_main(["robot", "info"])
    assert_clean_error(code, err, (2,), mentions="NERVO_PORT")


# --- the hostile cases -----------------------------------------------------------------------
def _damaged_checkpoint(path: Path, kind: str) -> None:
    path.mkdir(parents=True, exist_ok=True)
    ck = path / "checkpoint.npz"
    if kind == "garbage":
        ck.write_bytes(b"PK\x03\x04 not a zip at all" * 10)
        return
    meta = {"version": 1, "generation": 1, "seed": 1}
    if kind == "fields":  # a readable checkpoint whose fields are damaged
        meta.update(spec="x", preset={}, rng=3, best_fitness="a", best_generation=[],
                    evaluations=None, history=[{"evaluations": 1}])
    import io as _io

    buf = _io.BytesIO()
    np.savez(buf, meta=np.array(json.dumps(meta)), population=np.zeros((2, 2)))
    ck.write_bytes(buf.getvalue())


CASES = [
    # (argv, exit code, text in the error line); {tmp} and {file} are filled in
    (["evolve", "luxo2", "--population", "-5", "--out", "{tmp}/r"], 2, "--population"),
    (["evolve", "luxo2", "--population", "0", "--out", "{tmp}/r"], 2, "--population"),
    (["evolve", "luxo2", "--population", "1", "--out", "{tmp}/r"], 2, "--population"),
    (["evolve", "luxo2", "--population", "1000000000", "--out", "{tmp}/r"], 2, "--population"),
    (["evolve", "luxo2", "--population", "2", "--out", "{tmp}/r"], 2, "--population"),
    (["evolve", "luxo2", "--workers", "-2", "--out", "{tmp}/r"], 2, "--workers"),
    (["evolve", "luxo2", "--out", "{file}"], 2, "--out"),
    (["evolve", "luxo2", "--energy-weight", "nan", "--out", "{tmp}/r"], 2, "--energy-weight"),
    (["evolve", "luxo2", "--fall-penalty", "inf", "--out", "{tmp}/r"], 2, "--fall-penalty"),
    (["evolve-servo", "quadruped_xl330", "--energy-weight", "nan", "--out", "{tmp}/r"], 2,
     "--energy-weight"),
    (["evaluate-servo", str(QUAD_GAIT), "--body", "quadruped_xl330", "--fall-penalty", "inf"],
     2, "--fall-penalty"),
    (["evolve", "luxo2", "--resume", "{tmp}/garbage", "--generations", "2"], 1, "checkpoint"),
    (["evolve", "luxo2", "--resume", "{tmp}/fields", "--generations", "2"], 1, "damaged"),
    (["evolve", "luxo2", "--resume", "{tmp}/partial", "--generations", "2"], 1, "damaged"),
    (["evolve", "luxo2", "--resume", "{tmp}/upright", "--generations", "2"], 1,
     "best_upright.npz"),
    (["replay", str(LUXO_GAIT), "--seconds", "inf"], 2, "--seconds"),
    (["replay", str(LUXO_GAIT), "--fps", "0"], 2, "--fps"),
    (["replay", str(LUXO_GAIT), "--size", "0x0"], 2, "--size"),
    (["replay", str(LUXO_GAIT), "--render", "{file}/x.gif"], 2, "--render"),
    (["export", str(LUXO_GAIT), "--header", "{file}/x.h"], 2, "--header"),
    (["export", str(LUXO_GAIT), "--header", "{tmp}"], 2, "--header"),
    (["virtual-robot", "quadruped_xl330", "--plot", "{file}/p.png"], 2, "--plot"),
    (["robot", "telemetry", "--port", "/dev/null", "--plot", "{tmp}"], 2, "--plot"),
    (["robot", "telemetry", "--port", "/dev/null", "--seconds", "-1"], 2, "--seconds"),
    (["robot", "info", "--port", "/dev/null", "--timeout", "0"], 2, "--timeout"),
    (["upload", str(QUAD_GAIT), "--port", "/dev/null", "--timeout", "0"], 2, "--timeout"),
    (["compile", "{tmp}/run", "--body", "luxo2", "--step-us", "0", "--out", "{tmp}/c.gait"], 2,
     "--step-us"),
    (["cpg", "--csv", "{file}/x.csv"], 2, "--csv"),
    (["cpg", "--tau", "nan"], 2, "--tau"),
    (["virtual-robot", "no_such_body", "--write-demo-gait", "{tmp}/d.gait"], 1, "no_such_body"),
    (["virtual-robot", "{tmp}/bad_manifest.json", "--write-demo-gait", "{tmp}/d.gait"], 1,
     "bad_manifest.json"),
    (["bench", "eval", "quadruped_xl330", "--population", "0"], 2, "--population"),
    (["servo", "set-baud", "--port", "/dev/null", "--id", "1", "--new-baud", "0"], 2,
     "--new-baud"),
    (["servo", "set-id", "--port", "/dev/null", "--id", "300", "--new-id", "2"], 2, "--id"),
]


@pytest.fixture
def hostile_dir(tmp_path):
    (tmp_path / "a_file").write_text("x")
    for kind in ("garbage", "fields", "partial"):
        _damaged_checkpoint(tmp_path / kind, kind)
    (tmp_path / "upright").mkdir()
    (tmp_path / "upright" / "best_upright.npz").write_bytes(b"PK\x03\x04truncated")
    (tmp_path / "bad_manifest.json").write_text('{"format": 1, "name": 3')
    return tmp_path


@pytest.mark.parametrize("argv,code,text", CASES, ids=[" ".join(c[0][:4]) for c in CASES])
def test_hostile_case(argv, code, text, hostile_dir, monkeypatch):
    monkeypatch.delenv("NERVO_DEBUG", raising=False)
    argv = [a.format(tmp=hostile_dir, file=hostile_dir / "a_file") for a in argv]
    got, _, err = run_main(argv)
    assert_clean_error(got, err, (code,), mentions=text)


def test_evaluate_servo_on_another_body_is_an_error_not_nan(monkeypatch):
    """The gait of one servo body run on another: the controller refuses it, and the distance
    is NaN; that is an error (exit 1), never `+nan m` with exit 0."""
    # on a MuJoCo other than the gait's, evaluate also warns of that (a line of its own)
    from nervo.sim.evaluator import evaluate_cli
    monkeypatch.setattr(evaluate_cli, "mujoco_mismatch", lambda gait: None)
    code, out, err = run_main(["evaluate-servo", QUAD_GAIT, "--body", "biped_xl330",
                               "--trials", "1", "--duration", "0.2", "--no-randomize"])
    assert_clean_error(code, err, (1,), mentions="no distance")
    assert "nan" not in out


def test_a_generation_without_a_finite_fitness_is_an_error():
    from nervo.host.cognitive import evolution, genome, presets
    from nervo.host.errors import ResultError

    spec = genome.GenomeSpec(2, 6, 4)

    def nan_evaluator(batch):
        return np.full(len(batch), np.nan)

    with pytest.raises(ResultError, match="NaN or infinite"):
        evolution.run_evolution(nan_evaluator, spec, presets.THESIS.with_(population=4, height=4),
                                generations=2, seed=1)
    # one NaN among finite values is the worst individual, as before
    res = evolution.run_evolution(
        lambda b: np.where(np.arange(len(b)) == 0, np.nan, 1.0), spec,
        presets.THESIS.with_(population=4, height=4), generations=2, seed=1)
    assert res.best_fitness == 1.0


def test_virtual_robot_that_never_arms_ends_in_simulated_time():
    """--overload-after-s 0: the servos fault before the firmware arms them, so the walk
    never starts; the run still ends (a bound in simulated time), with a clear error."""
    code, out, err = run_nervo(["virtual-robot", "quadruped_xl330", "--gait", QUAD_GAIT,
                                "--seconds", "0.5", "--overload-after-s", "0", "--speed", "0"])
    assert_clean_error(code, err, (1,), last_line_only=True, mentions="did not arm")


# --- atomic writes ---------------------------------------------------------------------------
def test_write_atomic_keeps_the_old_file_when_a_write_fails(tmp_path, monkeypatch):
    from nervo.host import atomic
    from nervo.host.errors import InputError

    f = tmp_path / "best.json"
    atomic.write_atomic(f, "old")
    with pytest.raises(RuntimeError):
        with atomic.atomic_path(f) as tmp:
            Path(tmp).write_text("half")
            raise RuntimeError("killed")
    assert f.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["best.json"]
    assert f.read_text() == "old"
    with pytest.raises(InputError, match="cannot write"):
        atomic.write_atomic(f / "x", "x")          # a folder under a file
    atomic.write_atomic(tmp_path / "new" / "dir" / "f", "made")

    def full_disk(fd, data):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(atomic.os, "write", full_disk)
    with pytest.raises(InputError, match="No space left on device"):
        atomic.write_atomic(f, "new")
    monkeypatch.undo()
    assert f.read_text() == "old" and not list(tmp_path.glob("*.tmp-*"))
    assert (tmp_path / "new" / "dir" / "f").read_text() == "made"


def test_gait_watch_writes_best_upright_and_first_gait_atomically(tmp_path, monkeypatch):
    """A write of best_upright.npz that dies half-way leaves the previous one readable (it was
    written in place, and a truncated one crashed the resume)."""
    from nervo.sim.evaluator import evolve_run

    np.savez(tmp_path / "best_upright.npz", fitness=np.array(0.5), genes=np.zeros(3),
             generation=np.array(0))
    before = (tmp_path / "best_upright.npz").read_bytes()
    watch = evolve_run.GaitWatch(0.1, 0.0, tmp_path)

    class Ev:
        trials = 1

        def evaluate_info(self, batch):
            return np.array([1.0, 0.2]), np.array([False, False]), np.array([0.3, 0.0])

    watch.start(Ev())

    def dying_savez(file, **arrays):
        Path(file).write_bytes(b"PK\x03\x04half")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(np, "savez", dying_savez)
    with pytest.raises((OSError, NervoError)):
        watch.evaluate(_Batch(np.ones((2, 3)), 1))
    assert (tmp_path / "best_upright.npz").read_bytes() == before
    assert not list(tmp_path.glob("*.tmp-*"))
    monkeypatch.undo()
    watch = evolve_run.GaitWatch(0.1, 0.0, tmp_path)     # as a resume reads them back
    watch.start(Ev())
    watch.evaluate(_Batch(np.ones((2, 3)), 2))
    assert json.loads((tmp_path / "first_gait.json").read_text())["generation"] == 2
    with np.load(tmp_path / "best_upright.npz") as z:
        assert float(z["fitness"]) == 1.0


class _Batch:
    def __init__(self, genes, generation):
        self.genes, self.generation, self.trials = genes, generation, 1

    def __len__(self):
        return len(self.genes)
