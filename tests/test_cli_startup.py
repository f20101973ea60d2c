"""The command line answers at once: building the parser imports no numerical library."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from quadid.cli import SUBCOMMANDS

#: Libraries that cost seconds to import and that no ``--help`` needs.
HEAVY = ("numpy", "pandas", "scipy", "sklearn", "matplotlib", "pyarrow", "cvxpy", "highspy")

_PROBE = """
import json, sys
from quadid.cli import main
try:
    main({argv!r})
except SystemExit:
    pass
print(json.dumps(sorted(m for m in {heavy!r} if m in sys.modules)))
"""


def _heavy_modules_after(argv: list[str]) -> list[str]:
    code = _PROBE.format(argv=argv, heavy=HEAVY)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("argv", [["--help"], *[[sub, "--help"] for sub in SUBCOMMANDS],
                                  ["fit", "rotor", "--help"], ["fit", "pwa", "--help"]],
                         ids=lambda argv: " ".join(argv))
def test_help_imports_no_numerical_library(argv: list[str]) -> None:
    assert _heavy_modules_after(argv) == []


def test_parser_choices_match_the_registries() -> None:
    from matplotlib.backend_bases import FigureCanvasBase

    from ident.pwa.rates import TORQUE_SOURCES
    from ident.rotor.families import FAMILIES, PUBLISHED
    from ident.vehicle.scenarios import SCENARIOS
    from ident.vehicle.sim import CONTROLLERS, LOG_VARIABLES
    from quadid.cli import names, numbers
    from reach.relax import MAX_CELLS

    assert names.ROTOR_FAMILIES == tuple(FAMILIES)
    assert names.PUBLISHED_MAPS == tuple(PUBLISHED)
    assert names.FLIGHT_SCENARIOS == tuple(SCENARIOS)
    assert names.SIM_CONTROLLERS == CONTROLLERS
    assert names.SIM_LOG_VARIABLES == tuple(LOG_VARIABLES)
    assert names.RATES_TORQUE_SOURCES == TORQUE_SOURCES
    assert names.MAX_RELAX_CELLS == MAX_CELLS
    assert set(numbers.IMAGE_SUFFIXES) <= set(FigureCanvasBase.get_supported_filetypes())


def test_name_lists_take_commas_and_spaces() -> None:
    from quadid.cli.names import comma_list

    assert comma_list(["x1,x2", "y[-1]", "u,"]) == ["x1", "x2", "y[-1]", "u"]
    assert comma_list(None) is None
