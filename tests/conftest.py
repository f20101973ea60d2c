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
