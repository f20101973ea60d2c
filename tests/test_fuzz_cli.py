"""Fuzzing the command line's numeric options with hypothesis.

For every numeric option of every subcommand, any text is either accepted
as a finite number within the option's stated range or refused with one
line on stderr and exit code 1 (never a traceback, never a value out of
range let through). The cheap commands (``design``) are run in full on the
numbers they accept and must then print finite gains.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from quadid.cli import build_parser, main

#: Examples per option; ``QUADID_FUZZ_EXAMPLES`` asks for more, drawn at random instead of the fixed sequence.
EXAMPLES = int(os.environ.get("QUADID_FUZZ_EXAMPLES", "40"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize="QUADID_FUZZ_EXAMPLES" not in os.environ,
                database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

#: (argv before the option, option, kind, lo, hi, lo excluded): every numeric option of every subcommand.
OPTIONS = [
    (["verify", "m.json"], "--period", float, 0.0, 10.0, True),
    (["verify", "m.json"], "--horizon", float, 0.0, 3600.0, True),
    (["verify", "m.json"], "--step", float, 1e-4, 0.1, False),
    (["run"], "--period", float, 0.0, 10.0, True),
    (["run"], "--seed", int, 0, 2**32 - 1, False),
    (["run"], "--workers", int, 1, 256, False),
    (["run"], "--mass", float, 1e-4, 1e3, False),
    (["design", "rate"], "--wn", float, 1e-3, 1e4, False),
    (["design", "rate"], "--zeta", float, 1e-3, 100.0, False),
    (["design", "outer"], "--ratio", float, 5.0, 8.0, False),
    (["simulate", "--flight", "hover"], "--seed", int, 0, 2**32 - 1, False),
    (["simulate", "--flight", "hover"], "--duration", float, 0.1, 3600.0, False),
    (["simulate", "--flight", "hover"], "--mass", float, 0.0, 1.0, True),
    (["simulate", "--flight", "hover"], "--controller-hz", float, 50.0, 2000.0, False),
    (["fit", "rotor", "d.csv"], "--folds", int, 2, 100, False),
    (["fit", "rotor", "d.csv"], "--motors", int, 1, 16, False),
    (["fit", "rotor", "d.csv", "--flight"], "--mass", float, 0.0, 1e3, True),
    (["fit", "rotor", "d.csv", "--flight"], "--arm", float, 1e-4, 10.0, False),
    (["fit", "rotor", "d.csv", "--flight"], "--rate", float, 0.0, 1e4, True),
    (["fit", "pwa", "d.csv", "--preset", "rates"], "--dt", float, 0.0, 10.0, True),
    (["fit", "pwa", "d.csv", "--preset", "rates"], "--torque-delay", float, 0.0, 1.0, False),
    (["fit", "pwa", "d.csv", "--preset", "rates", "--refine"], "--observer", int, 0, 1000, False),
    (["fit", "pwa", "d.csv", "--preset", "rates"], "--seed", int, 0, 2**32 - 1, False),
    (["fit", "pwa", "d.csv", "--preset", "rates"], "--max-modes", int, 1, 20, False),
    (["fit", "pwa", "d.csv", "--preset", "rates"], "--local-size", int, 2, 100_000, False),
]

#: Text a hostile user might type for a number.
NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(-1e4, 1e4).map(str),
    st.integers(-(2**70), 2**70).map(str),
    st.sampled_from(["nan", "inf", "-inf", "1e308", "1e999", "-1", "0", "-0", "1e-9", "5e-324", "0x10", "1_000",
                     " 7 ", "", "junk", "1,2", "--", "\x00", "2\n3", "١٢"]),
    st.text(max_size=8),
)


def _parse(argv: list[str]) -> tuple[object, int | None, str]:
    """Parse ``argv`` without running it: (namespace or None, exit code or None, stderr)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            return build_parser().parse_args(argv), None, err.getvalue()
        except SystemExit as exc:
            return None, exc.code, err.getvalue()


def _numeric_options(parser: argparse.ArgumentParser, path: tuple[str, ...]):
    """(subcommand path, flag) of every option parsed by a number or integer ``type=`` of :mod:`quadid.cli.numbers`."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _numeric_options(sub, (*path, name))
        elif getattr(action.type, "__name__", "") in ("number", "integer"):
            yield path, action.option_strings[-1]


def test_every_numeric_option_is_fuzzed():
    def command(words) -> tuple[str, ...]:
        return tuple(words[:2]) if words[0] == "fit" else (words[0],)

    fuzzed = {(command(prefix), option) for prefix, option, *_ in OPTIONS}
    assert {(command(path), option) for path, option in _numeric_options(build_parser(), ())} <= fuzzed


@pytest.mark.parametrize("prefix, option, kind, lo, hi, open_lo", OPTIONS,
                         ids=[f"{' '.join(o[0][:2])} {o[1]}" for o in OPTIONS])
@FUZZ
@given(text=NUMBERS)
def test_a_numeric_option_is_in_range_or_refused_in_one_line(prefix, option, kind, lo, hi, open_lo, text):
    args, code, err = _parse([*prefix, f"{option}={text}"])
    if args is None:
        assert code == 1
        lines = err.splitlines()
        assert len(lines) == 1 and option in lines[0] and "Traceback" not in err and lines[0].isprintable()
        return
    value = getattr(args, option.lstrip("-").replace("-", "_"))
    assert isinstance(value, kind) and math.isfinite(value)
    assert (value > lo if open_lo else value >= lo) and value <= hi


@FUZZ
@given(wn=NUMBERS, zeta=NUMBERS)
def test_design_runs_on_what_it_accepts_and_refuses_the_rest(wn, zeta):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["design", "rate", f"--wn={wn}", f"--zeta={zeta}", "--json"])
    assert code in (0, 1)
    if code == 1:
        assert len(err.getvalue().splitlines()) == 1
        return
    axes = json.loads(out.getvalue())["axes"]
    assert all(math.isfinite(a[k]) and a[k] > 0 for a in axes.values() for k in ("K_I", "K_f"))


@FUZZ
@example(poles="1.27e+308+1.27e+308j,1.27e+308-1.27e+308j")      # abs() overflowed (found by the fuzzing)
@given(poles=st.one_of(st.lists(NUMBERS, min_size=1, max_size=3).map(",".join),
                       st.tuples(st.floats(), st.floats()).map(lambda c: f"{c[0]}+{c[1]}j,{c[0]}-{c[1]}j")))
def test_design_poles_are_checked(poles):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["design", "rate", f"--poles={poles}", "--json"])
    assert code in (0, 1)
    if code == 1:
        assert len(err.getvalue().splitlines()) == 1
    else:
        axes = json.loads(out.getvalue())["axes"]
        assert all(math.isfinite(a[k]) for a in axes.values() for k in ("K_I", "K_f"))


@pytest.mark.parametrize("argv, message", [
    (["verify", "M", "--relax", "cells:100000"], "K in 1..32"),
    (["verify", "M", "--plot", "x.notanimage"], "not an image file name"),
    (["verify", "M", "--plot", "."], "is a folder"),
    (["simulate", "--scenario", "paper-rates", "--plot", "/tmp/"], "is a folder"),
    (["fit", "rotor", "d.csv", "--flight", "--inertia", "1e-5,nan,1e-5"], "--inertia"),
    (["fit", "pwa", "d.csv", "--preset", "rates", "--modes", "0"], "--modes"),
    (["run", "--modes", "auto2"], "--modes"),
])
def test_options_out_of_range_are_refused(argv, message):
    args, code, err = _parse(argv)
    assert args is None and code == 1 and message in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("argv, message", [
    (["design", "outer", "--model", "models/crazyflie1-paper.json"], "--model applies to design rate only"),
    (["design", "rate", "--ratio", "6"], "--ratio applies to design outer only"),
    (["simulate", "--scenario", "paper-rates", "--seed", "3"], "--seed do not apply with --scenario"),
    (["simulate", "--flight", "hover", "-o", "x.usd", "--plot", "p.png"], "--plot do not apply with --flight"),
    (["fit", "rotor", "d.csv", "--mass", "0.03"], "--mass do not apply without --flight"),
    (["fit", "rotor", "d.csv", "--flight", "--folds", "3"], "--folds do not apply with --flight"),
    (["verify", "models/crazyflie1-paper.json", "--exog", "vbat=3:4"], "--exog does not apply to"),
    (["verify", "models/pwa-rates-sim.json", "--relax", "mc4"], "--relax does not apply to"),
])
def test_an_option_that_does_not_apply_is_an_error(argv, message, repo_root, capsys, monkeypatch):
    monkeypatch.chdir(repo_root)
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert message in err and len(err.splitlines()) == 1
