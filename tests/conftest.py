"""Shared test fixtures.

Real reference data lives in ``../shared/data`` beside the repository; tests that
need it take the ``shared_data`` fixture and are skipped when it is absent.
"""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Path of ``../shared/data``; skips the test when it does not exist."""
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is not present")
    return SHARED_DATA


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """Path of the repository's top folder (for ``logs/`` and ``models/``)."""
    return REPO


@pytest.fixture(scope="session")
def pwm_vehicle_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A complete vehicle description for the PWM torque path of simulated flights (``fit pwa --vehicle``).

    With it and ``--torques pwm --torque-delay 0`` nothing is identified on the
    logs, so copies of one flight in formats with and without rotor speeds give
    the same rate design.
    """
    from ident.modelio import save_model
    from ident.pwa.rates import nominal_vehicle
    from ident.vehicle.sim import CF21_NOMINAL

    path = tmp_path_factory.mktemp("vehicle") / "vehicle.json"
    save_model(nominal_vehicle(CF21_NOMINAL, 0.03), path)
    return path
