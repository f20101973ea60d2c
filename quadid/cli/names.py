"""Names the parsers offer as choices, kept here so that building the parser imports no numerical library.

Each tuple mirrors a registry of :mod:`ident`; ``tests/test_cli_startup.py``
checks that they agree.
"""

from __future__ import annotations

#: Keys of :data:`ident.rotor.families.FAMILIES`.
ROTOR_FAMILIES: tuple[str, ...] = ("quadratic_pwm", "cubic_pwm", "cubic_vmotor", "dcmotor", "two_stage_rpm")
#: Keys of :data:`ident.rotor.families.PUBLISHED`.
PUBLISHED_MAPS: tuple[str, ...] = ("forster2015", "firmware_cf21_legacy")
#: Keys of :data:`ident.vehicle.scenarios.SCENARIOS`.
FLIGHT_SCENARIOS: tuple[str, ...] = ("hover", "rate-steps", "attitude-steps", "chirp", "multisine", "figure8",
                                     "figure8-multisine", "circle", "yaw-spin")
#: :data:`ident.vehicle.sim.CONTROLLERS`.
SIM_CONTROLLERS: tuple[str, ...] = ("paper", "firmware-pid")
#: Keys of :data:`ident.vehicle.sim.LOG_VARIABLES`.
SIM_LOG_VARIABLES: tuple[str, ...] = ("full", "ident", "ident-rpm")
#: :data:`ident.pwa.rates.TORQUE_SOURCES`, where the rates preset takes its torques from.
RATES_TORQUE_SOURCES: tuple[str, ...] = ("auto", "rotor-speed", "pwm")
#: :data:`reach.relax.MAX_CELLS`, the largest K of ``--relax cells:K``.
MAX_RELAX_CELLS = 32


def comma_list(values: list[str] | None) -> list[str] | None:
    """Names given space-separated, comma-separated, or both (``a,b c`` -> ``[a, b, c]``)."""
    if values is None:
        return None
    return [name.strip() for value in values for name in value.split(",") if name.strip()]
