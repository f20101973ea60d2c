"""Random firmware-unit log variables, the input every format writer's ``flight_*`` helper takes.

The simulator's :attr:`ident.vehicle.sim.FlightResult.log` has this layout too; this
generator gives the format tests and benchmarks data of any length without
flying a simulation.
"""

from __future__ import annotations

import numpy as np


def random_firmware_log(rows: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Variables of a 500 Hz log in firmware units: float32 gyro (deg/s), acc (g), vbat (V); integer PWM, rpm.

    Parameters
    ----------
    rows
        Number of samples.
    seed
        Seed of the values.

    Returns
    -------
    dict
        ``timestamp_us``, ``gyro.x..z``, ``acc.x..z``, ``motor.m1..m4``, ``pm.vbat``, ``rpm.m1..m4``
        (rev/min, as the RPM deck logs them).
    """
    rng = np.random.default_rng(seed)
    log: dict[str, np.ndarray] = {"timestamp_us": 1_000_000 + np.arange(rows, dtype=np.int64) * 2000}
    for a in "xyz":
        log[f"gyro.{a}"] = rng.normal(0, 50, rows).astype(np.float32)
        log[f"acc.{a}"] = rng.normal(0, 1, rows).astype(np.float32)
    for k in range(1, 5):
        log[f"motor.m{k}"] = rng.integers(0, 65536, rows)
    log["pm.vbat"] = rng.uniform(3.5, 4.2, rows).astype(np.float32)
    for k in range(1, 5):
        log[f"rpm.m{k}"] = rng.integers(0, 30000, rows)
    return log
