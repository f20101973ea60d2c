"""Thrust-stand tables: readers, tare, reading updates, PWM levels and steady rows.

A thrust-stand table is a sequence of rows, each with the PWM command sent to
the motors, the battery voltage, the force the load cell reads (and, where
logged, the rotor speeds). Two layouts are read:

* the Bitcraze / IMRCLab layout (``crazyflie-system-id``): columns
  ``weight[g]`` (total force of the 4 motors, gram-force), ``pwm`` (the same
  command on all motors), ``vbat[V]``, ``rpm1..rpm4`` [rev/min], ``v[V]``,
  ``i[A]``, ``p[W]``;
* any CSV with a column map, e.g.
  ``{"pwm": "cmd", "vbat": "vbat", "force": "thrust", "rpm": ["rpm"]}``,
  its force unit (``g``, ``kg`` or ``N``) and the number of motors the force is
  the total of.

Such tables are sweeps: the command steps and the rotor speed and the reading
follow with a lag, and the load cell often holds one reading for several rows
(sample-and-hold). :func:`reading_updates` finds the rows where a new reading
arrives and :func:`steady_mask` the rows where command, reading and rotor speeds
have settled; when a sweep never settles (the Bitcraze 2021 table steps every
10 rows while the motors need about 30 rows to settle) the fit models the
measurement dynamics instead (see :mod:`ident.rotor.fit`).
"""

from __future__ import annotations

import hashlib
import io
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ident.errors import FitError, LogFormatError

#: Standard gravity [m/s^2]: 1 gram-force = G0 / 1000 N.
G0 = 9.80665
#: Column map of the Bitcraze / IMRCLab layout.
BITCRAZE_COLUMNS: dict[str, object] = {
    "pwm": "pwm",
    "vbat": "vbat[V]",
    "force": "weight[g]",
    "rpm": ["rpm1", "rpm2", "rpm3", "rpm4"],
}
_FORCE_TO_GRAMS = {"g": 1.0, "kg": 1000.0, "N": 1000.0 / G0}
_SPEED_TO_RPM = {"rpm": 1.0, "rad/s": 60.0 / (2.0 * np.pi)}


@dataclass(frozen=True)
class StandTable:
    """One thrust-stand table in SI-friendly units.

    Attributes
    ----------
    path
        The file it was read from (``"<memory>"`` for tables built in code).
    sha256
        Hex sha256 of the file (``""`` for tables built in code).
    pwm
        Motor command per row [count, 0..65535], shape (n,); the same command
        on every motor.
    vbat
        Battery voltage per row [V], shape (n,).
    force_g
        Raw load-cell reading per row: total force of the ``n_motors`` motors
        [gram-force], shape (n,), tare not removed.
    n_motors
        How many motors the reading is the total of.
    rpm
        Rotor speeds [rev/min], shape (n, n_motors), or ``None``.
    """

    path: str
    sha256: str
    pwm: np.ndarray
    vbat: np.ndarray
    force_g: np.ndarray
    n_motors: int
    rpm: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = self.pwm.shape[0]
        if self.vbat.shape != (n,) or self.force_g.shape != (n,):
            raise FitError(f"{self.path}: pwm, vbat and force must have one value per row")
        if self.rpm is not None and self.rpm.shape != (n, self.n_motors):
            raise FitError(f"{self.path}: rpm must have shape (rows, {self.n_motors})")
        for name in ("pwm", "vbat", "force_g", "rpm"):
            value = getattr(self, name)
            if value is not None:
                value.setflags(write=False)

    @property
    def rows(self) -> int:
        """Number of rows."""
        return int(self.pwm.shape[0])

    @property
    def omega(self) -> np.ndarray | None:
        """Rotor speeds [rad/s], shape (n, n_motors), or ``None``."""
        return None if self.rpm is None else self.rpm * (2.0 * np.pi / 60.0)

    def to_frame(self) -> pd.DataFrame:
        """The table in the Bitcraze layout (``weight[g]``, ``pwm``, ``vbat[V]``, ``rpmN``)."""
        frame = pd.DataFrame({"weight[g]": self.force_g, "pwm": self.pwm, "vbat[V]": self.vbat})
        if self.rpm is not None:
            for m in range(self.n_motors):
                frame[f"rpm{m + 1}"] = self.rpm[:, m]
        return frame


def table_from_frame(
    frame: pd.DataFrame,
    columns: Mapping[str, object] | None = None,
    *,
    force_unit: str = "g",
    n_motors: int = 4,
    rpm_unit: str = "rpm",
    path: str = "<memory>",
    sha256: str = "",
) -> StandTable:
    """Build a :class:`StandTable` from a data frame and a column map.

    Parameters
    ----------
    frame
        The rows.
    columns
        Map of ``pwm``, ``vbat``, ``force`` to column names, and optionally
        ``rpm`` to a list of column names (one per motor, or one shared by
        all); the Bitcraze layout when ``None``.
    force_unit
        Unit of the force column: ``"g"`` (gram-force), ``"kg"`` or ``"N"``.
    n_motors
        How many motors the force column is the total of.
    rpm_unit
        ``"rpm"`` or ``"rad/s"``.
    path, sha256
        Where the rows came from, for error messages and provenance.

    Raises
    ------
    LogFormatError
        A column is missing or a cell is not a finite number (the row number
        counts the header as row 1).
    """
    cmap = dict(BITCRAZE_COLUMNS if columns is None else columns)
    if force_unit not in _FORCE_TO_GRAMS:
        raise FitError(f"force unit must be one of {sorted(_FORCE_TO_GRAMS)}, got {force_unit!r}")
    if rpm_unit not in _SPEED_TO_RPM:
        raise FitError(f"rpm unit must be one of {sorted(_SPEED_TO_RPM)}, got {rpm_unit!r}")
    if n_motors < 1:
        raise FitError(f"n_motors must be >= 1, got {n_motors}")
    for key in ("pwm", "vbat", "force"):
        if key not in cmap:
            raise FitError(f"column map needs a {key!r} entry, got {sorted(cmap)}")

    def numeric(name: object) -> np.ndarray:
        if name not in frame.columns:
            raise LogFormatError(path, f"no column {name!r} (columns: {list(frame.columns)})")
        values = pd.to_numeric(frame[name], errors="coerce").to_numpy(dtype=float)
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            row = int(bad[0])
            raise LogFormatError(
                path, f"column {name!r}: {frame[name].iloc[row]!r} is not a finite number", row + 2
            )
        return values

    rpm = None
    rpm_cols = cmap.get("rpm")
    if rpm_cols:
        names = [rpm_cols] if isinstance(rpm_cols, str) else list(rpm_cols)  # type: ignore[arg-type]
        if len(names) not in (1, n_motors):
            raise FitError(f"rpm needs 1 or {n_motors} columns, got {names}")
        speeds = np.column_stack([numeric(c) for c in names]) * _SPEED_TO_RPM[rpm_unit]
        rpm = np.repeat(speeds, n_motors, axis=1) if len(names) == 1 else speeds
    pwm = numeric(cmap["pwm"])
    if pwm.min() < 0 or pwm.max() > 65535:
        row = int(np.flatnonzero((pwm < 0) | (pwm > 65535))[0])
        raise LogFormatError(path, f"pwm {pwm[row]} outside 0..65535", row + 2)
    return StandTable(
        path=path,
        sha256=sha256,
        pwm=pwm,
        vbat=numeric(cmap["vbat"]),
        force_g=numeric(cmap["force"]) * _FORCE_TO_GRAMS[force_unit],
        n_motors=int(n_motors),
        rpm=rpm,
    )


def read_thrust_stand(
    path: str | os.PathLike[str],
    columns: Mapping[str, object] | None = None,
    *,
    force_unit: str = "g",
    n_motors: int = 4,
    rpm_unit: str = "rpm",
) -> StandTable:
    """Read a thrust-stand CSV: the Bitcraze layout, or any layout with a column map.

    Parameters
    ----------
    path
        The CSV file.
    columns, force_unit, n_motors, rpm_unit
        As in :func:`table_from_frame`; with ``columns=None`` the file must have
        the Bitcraze columns ``weight[g]``, ``pwm`` and ``vbat[V]`` (``rpm1..4``
        are used when present).

    Raises
    ------
    LogFormatError
        The file is not a CSV table, lacks a column or has a bad cell.
    OSError
        The file cannot be opened.
    """
    name = str(path)
    data = Path(path).read_bytes()   # hashed as read: the sha256 is that of the bytes parsed
    try:
        frame = pd.read_csv(io.BytesIO(data))
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise LogFormatError(name, f"not a CSV table ({exc})") from None
    if frame.empty:
        raise LogFormatError(name, "no rows")
    cmap = columns
    if cmap is None:
        cmap = {k: v for k, v in BITCRAZE_COLUMNS.items() if k != "rpm"}
        rpm_cols = [c for c in BITCRAZE_COLUMNS["rpm"] if c in frame.columns]  # type: ignore[union-attr]
        if len(rpm_cols) == n_motors:
            cmap["rpm"] = rpm_cols
    return table_from_frame(
        frame,
        cmap,
        force_unit=force_unit,
        n_motors=n_motors,
        rpm_unit=rpm_unit,
        path=name,
        sha256=hashlib.sha256(data).hexdigest(),
    )


def estimate_tare(table: StandTable, default: float = 0.0) -> float:
    """The load-cell reading with the motors at rest [gram-force].

    The median reading over the rows with PWM 0 (and, when logged, all rotor
    speeds 0); ``default`` when there are no such rows.
    """
    rest = table.pwm == 0
    if table.rpm is not None:
        rest &= np.all(table.rpm == 0, axis=1)
    return float(np.median(table.force_g[rest])) if rest.any() else float(default)


def reading_updates(force: np.ndarray, *, last: bool = False) -> np.ndarray:
    """Rows where the load cell delivers a new reading (or, with ``last``, its last row).

    A load cell read slower than the table is written holds its value for
    several rows. A row is an update when its value differs from the row
    before (the first row always is); with ``last=True`` the row kept for each
    held reading is its last one instead (the one a steady test over the rows
    before it can vouch for). When fewer than 1 row in 20 repeats its
    predecessor the reading is taken as not held and every row is an update.

    Returns
    -------
    numpy.ndarray
        Boolean mask, shape (n,).
    """
    values = np.asarray(force, dtype=float)
    changed = np.r_[True, np.diff(values) != 0]
    if changed.mean() > 0.95:
        return np.ones_like(changed)
    return np.r_[changed[1:], True] if last else changed


def level_ids(pwm: np.ndarray) -> np.ndarray:
    """Index of the run of constant PWM each row belongs to (0, 1, 2, ...)."""
    values = np.asarray(pwm)
    return np.r_[0, np.cumsum(np.diff(values) != 0)]


def level_folds(pwm: np.ndarray, levels: Sequence[float], k: int) -> np.ndarray:
    """Cross-validation fold of each row, by PWM level.

    The distinct levels ``levels`` (sorted, PWM > 0) are dealt round-robin to
    ``k`` folds, so every fold spans the whole range and a held-out level was
    never seen in training (neither on the way up nor on the way down).

    Returns
    -------
    numpy.ndarray
        Fold index per row, shape (n,); -1 for rows with PWM 0 or a level not
        in ``levels``.
    """
    order = {float(v): i % k for i, v in enumerate(sorted(levels))}
    return np.array([order.get(float(v), -1) for v in np.asarray(pwm)], dtype=int)


def noise_std(values: np.ndarray) -> float:
    """Robust estimate of white measurement noise: from the median absolute second difference.

    Second differences cancel steps' plateaus and linear creeps, so the
    estimate is that of the noise, not of the sweep (``sigma = 1.4826 median
    |x[i+1] - 2 x[i] + x[i-1]| / sqrt(6)``).
    """
    x = np.asarray(values, dtype=float)
    if x.size < 3:
        return 0.0
    return float(1.4826 * np.median(np.abs(np.diff(x, 2))) / np.sqrt(6.0))


def steady_mask(
    table: StandTable,
    *,
    settle_rows: int = 10,
    force_tol_g: float = 0.2,
    force_rel_tol: float = 0.01,
    rpm_rel_tol: float = 0.01,
    noise_sigmas: float = 6.0,
) -> np.ndarray:
    """Rows where the command, the reading and the rotor speeds have settled.

    Row ``i`` is steady when the PWM (> 0) has been the same for the last
    ``settle_rows`` rows ``i - settle_rows + 1 .. i`` and over those rows the
    reading varies by at most ``max(force_tol_g, force_rel_tol * |reading|,
    noise_sigmas * noise)`` and each rotor speed (when logged) by at most
    ``max(rpm_rel_tol * speed, noise_sigmas * noise)``, with the noise of each
    signal estimated by :func:`noise_std`.

    Returns
    -------
    numpy.ndarray
        Boolean mask, shape (n,).
    """
    if settle_rows < 2:
        raise FitError(f"settle_rows must be >= 2, got {settle_rows}")
    n = table.rows
    steady = np.zeros(n, dtype=bool)
    if n < settle_rows:
        return steady
    windows = np.lib.stride_tricks.sliding_window_view
    last = slice(settle_rows - 1, None)

    def spread(x: np.ndarray) -> np.ndarray:
        w = windows(x, settle_rows)
        return w.max(axis=1) - w.min(axis=1)

    ok = (spread(table.pwm) == 0) & (table.pwm[last] > 0)
    force_noise = noise_sigmas * noise_std(table.force_g)
    ok &= spread(table.force_g) <= np.maximum.reduce(
        [np.full(n - settle_rows + 1, force_tol_g), force_rel_tol * np.abs(table.force_g[last]),
         np.full(n - settle_rows + 1, force_noise)]
    )
    if table.rpm is not None:
        for m in range(table.n_motors):
            speed = table.rpm[:, m]
            tol = np.maximum(rpm_rel_tol * np.abs(speed[last]), noise_sigmas * noise_std(speed))
            ok &= spread(speed) <= tol
    steady[last] = ok
    return steady
