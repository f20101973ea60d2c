"""Versioned JSON files for every model type, with provenance.

A model file is one JSON object::

    {"type": "rotor_map", "version": 1, "provenance": {...}, "model": {...}}

``type`` names a class registered with :func:`register_model`; ``model`` is what
that class's ``to_dict`` returned and its ``from_dict`` accepts. ``provenance``
records the package version, the options used and the sha256 of every input
file, so any step can be re-run from ``models/`` without the raw logs.

Every model is checked when it is loaded and before it is saved
(:func:`model_defects`): every number in the file is finite (no ``NaN``,
``Infinity`` or ``1e999``), physical parameters lie in the range a small
vehicle can have, error bounds are non-negative, and the regions of a PWA
model partition its domain box (:mod:`ident.pwa.partition`). A model that
fails is refused with :class:`ModelFileError` naming the defect (and the
mode), never used.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import importlib
import json
import os
from collections.abc import Callable, Iterable, Mapping
from importlib import metadata
from pathlib import Path
from typing import Any, Protocol, TypeVar

from ident.errors import ModelFileError


class SavableModel(Protocol):
    """What a class needs to be saved by :func:`save_model`."""

    def to_dict(self) -> dict[str, Any]: ...

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "SavableModel": ...


_T = TypeVar("_T")
_REGISTRY: dict[str, tuple[type, int]] = {}
#: Modules that define model types; imported on first look-up of an unknown type.
_MODEL_MODULES = ("ident.vehicle.quadrotor", "ident.vehicle.description", "ident.rotor.map", "ident.pwa.model")


def _registered(type_name: str) -> bool:
    if type_name not in _REGISTRY:
        for module in _MODEL_MODULES:
            importlib.import_module(module)
    return type_name in _REGISTRY


def register_model(type_name: str, version: int) -> Callable[[type[_T]], type[_T]]:
    """Class decorator: make a model class savable under ``type_name``.

    Parameters
    ----------
    type_name
        The ``type`` written into files, e.g. ``"rotor_map"``.
    version
        The current file-format version of that type; files of another version
        are refused with :class:`ModelFileError`.
    """

    def decorate(cls: type[_T]) -> type[_T]:
        _REGISTRY[type_name] = (cls, version)
        cls.model_type = type_name  # type: ignore[attr-defined]
        return cls

    return decorate


def package_version() -> str:
    """The installed version of the ``quadid`` distribution (or ``"unknown"``)."""
    try:
        return metadata.version("quadid")
    except metadata.PackageNotFoundError:
        return "unknown"


def file_sha256(path: str | os.PathLike[str], chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file's bytes, read in chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            digest.update(block)
    return digest.hexdigest()


def make_provenance(
    inputs: Iterable[str | os.PathLike[str]] = (),
    options: Mapping[str, Any] | None = None,
    input_sha256: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """Build the ``provenance`` block of a model file.

    Parameters
    ----------
    inputs
        Files the model was computed from; each is hashed.
    options
        The options of the step that made the model (JSON-serialisable).
    input_sha256
        Already known hashes ``{path: sha256}`` (e.g. from a FlightLog's
        metadata), merged with those of ``inputs``.
    """
    hashes = dict(input_sha256 or {})
    for p in inputs:
        hashes[str(p)] = file_sha256(p)
    return {
        "package": "quadid",
        "package_version": package_version(),
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "inputs": [{"path": k, "sha256": v} for k, v in sorted(hashes.items())],
        "options": dict(options or {}),
    }


def model_document(model: SavableModel, provenance: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The JSON document of ``model`` (what :func:`save_model` writes)."""
    type_name = getattr(type(model), "model_type", None)
    if type_name not in _REGISTRY:
        raise ModelFileError(f"{type(model).__name__} is not a registered model type")
    _, version = _REGISTRY[type_name]
    return {
        "type": type_name,
        "version": version,
        "provenance": dict(provenance) if provenance is not None else make_provenance(),
        "model": model.to_dict(),
    }


def save_model(
    model: SavableModel,
    path: str | os.PathLike[str],
    provenance: Mapping[str, Any] | None = None,
) -> Path:
    """Check ``model`` (:func:`check_model`), write it as a versioned JSON file and return its path."""
    out = Path(path)
    check_model(model, f"{out} (not written)")
    out.parent.mkdir(parents=True, exist_ok=True)
    doc = model_document(model, provenance)
    out.write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    return out


def _finite_float(text: str) -> float:
    value = float(text)
    if value != value or value in (float("inf"), float("-inf")):
        raise ValueError(f"number {text} is not finite")
    return value


def _no_constant(text: str) -> float:
    raise ValueError(f"{text} is not a number JSON allows")


def read_json(path: str | os.PathLike[str], error: type[Exception] = ModelFileError) -> Any:
    """Parse a JSON file, refusing what Python's parser lets through.

    ``NaN``, ``Infinity`` and numbers that overflow a float (``1e999``) are
    refused, and so is nesting too deep to parse (a ``RecursionError``).

    Raises
    ------
    Exception
        Of type ``error`` (a one-argument error class, :class:`ModelFileError`
        by default), with the path and what was wrong, on a missing,
        unreadable, non-UTF-8 or malformed file.
    """
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except IsADirectoryError:
        raise error(f"{path}: is a folder, not a JSON file") from None
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise error(f"{path}: cannot be read ({exc.strerror or exc})") from None
    try:
        return json.loads(text, parse_float=_finite_float, parse_constant=_no_constant)
    except json.JSONDecodeError as exc:
        raise error(f"{path}: not JSON ({exc.msg} at line {exc.lineno} column {exc.colno})") from None
    except RecursionError:
        raise error(f"{path}: JSON nested too deeply to read") from None
    except ValueError as exc:
        raise error(f"{path}: {exc}") from None


def read_document(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and check the envelope of a model file without building the model."""
    doc = read_json(path)
    if not isinstance(doc, dict) or "type" not in doc or "model" not in doc:
        raise ModelFileError(f"{path}: not a quadid model file (no 'type'/'model' keys)")
    type_name = doc["type"]
    if not isinstance(type_name, str) or not _registered(type_name):
        raise ModelFileError(f"{path}: unknown model type {type_name!r}")
    _, version = _REGISTRY[type_name]
    if doc.get("version") != version:
        raise ModelFileError(
            f"{path}: {type_name} file version {doc.get('version')!r}, this quadid reads {version}"
        )
    return doc


def model_from_document(doc: Mapping[str, Any], source: str = "<document>") -> Any:
    """Build the model held by a checked document (see :func:`read_document`) and check it.

    Raises
    ------
    ModelFileError
        If the ``model`` block does not build or the model fails :func:`model_defects`.
    """
    cls, _ = _REGISTRY[doc["type"]]
    try:
        model = cls.from_dict(doc["model"])
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
        what = f"missing field {exc}" if isinstance(exc, KeyError) else str(exc)
        raise ModelFileError(f"{source}: malformed {doc['type']} model ({what})") from None
    check_model(model, source)
    return model


def load_model(path: str | os.PathLike[str]) -> Any:
    """Load any registered model type from its JSON file and check it (:func:`model_defects`).

    Raises
    ------
    ModelFileError
        If the file is missing, not JSON, of an unknown type or version, its
        ``model`` block does not build, or the model fails its checks.
    """
    return model_from_document(read_document(path), str(path))


# ----------------------------------------------------------------------------- checks

#: Ranges a small vehicle's physical parameters must lie in (SI units): beyond them the
#: arithmetic of the analyses overflows or loses every digit.
QUADROTOR_RANGES: dict[str, tuple[float, float]] = {
    "m": (1e-4, 1e3), "g": (0.1, 100.0), "Jx": (1e-12, 1e3), "Jy": (1e-12, 1e3), "Jz": (1e-12, 1e3),
    "arm": (1e-4, 10.0), "yaw_torque_coeff": (1e-9, 1.0),
}
#: Largest number of modes a PWA model may have.
MAX_PWA_MODES = 256


def _finite(values: Any) -> bool:
    import numpy as np

    arr = np.asarray(values, dtype=float)
    return bool(np.all(np.isfinite(arr)))


def _quadrotor_defects(model: Any) -> list[str]:
    out = []
    for name, (lo, hi) in QUADROTOR_RANGES.items():
        value = getattr(model, name)
        if not lo <= value <= hi:
            out.append(f"{name} = {value!r} is outside [{lo:g}, {hi:g}]")
    return out


def _rotor_map_defects(model: Any) -> list[str]:
    out = []
    for name in ("coef", "torque_coef", "support"):
        if not _finite(getattr(model, name)):
            out.append(f"{name} has non-finite values")
    p_lo, p_hi = model.pwm_range
    if not (_finite(model.pwm_range) and 0 <= p_lo <= p_hi <= 65535):
        out.append(f"pwm_range {list(model.pwm_range)} is not 0 <= lo <= hi <= 65535")
    v_lo, v_hi = model.vbat_range
    if not (_finite(model.vbat_range) and 0 < v_lo <= v_hi <= 100):
        out.append(f"vbat_range {list(model.vbat_range)} is not 0 < lo <= hi <= 100 V")
    if not 1 <= model.n_motors <= 16:
        out.append(f"n_motors = {model.n_motors} is outside 1..16")
    if model.residual is not None:
        for name, value in model.residual.to_dict().items():
            if isinstance(value, float) and not (value >= 0 and _finite(value)):
                out.append(f"residual.{name} = {value!r} is not a finite bound >= 0")
    lag = model.lag
    if lag is not None:
        if not 0 < lag.alpha_per_row <= 1:
            out.append(f"lag.alpha_per_row = {lag.alpha_per_row!r} is outside (0, 1]")
        if not 0 <= lag.delay_rows <= 10_000:
            out.append(f"lag.delay_rows = {lag.delay_rows!r} is outside 0..10000")
        if not (_finite(lag.beta_per_row) and lag.beta_per_row >= 0):
            out.append(f"lag.beta_per_row = {lag.beta_per_row!r} is not finite and >= 0")
    return out


def _pwa_defects(model: Any) -> list[str]:
    import numpy as np

    from ident.pwa.partition import PartitionTooComplex, partition_defects

    out = []
    if not 0 < model.dt <= 10 or not _finite(model.dt):
        out.append(f"dt = {model.dt!r} is outside (0, 10] s")
    if model.n_modes > MAX_PWA_MODES:
        return out + [f"{model.n_modes} modes, more than the {MAX_PWA_MODES} quadid checks"]
    bounds = ("residual_max", "residual_rms", "validation_residual_max", "validation_residual_rms",
              "conformance_residual_max")
    for i, mode in enumerate(model.modes):
        for name in bounds:
            value = getattr(mode, name)
            if value is not None and np.any(value < 0):
                k = int(np.flatnonzero(value < 0)[0])
                out.append(f"mode {i}: {name} of {model.outputs[k]} is {float(value[k])!r} < 0 (a bound must be >= 0)")
    if not np.any(model.domain_hi > model.domain_lo):
        return out + ["the domain box is a single point"]
    try:
        defects = partition_defects([(m.H, m.h) for m in model.modes], model.domain_lo, model.domain_hi)
    except PartitionTooComplex as exc:
        return out + [f"the partition is too complex to check ({exc}); refused"]
    for d in defects:
        where = "" if d.point is None else " around " + ", ".join(
            f"{n}={v:.6g}" for n, v in zip(model.regressors, d.point))
        if d.kind == "empty":
            out.append(f"mode {d.modes[0]}: its region is empty inside the domain box")
        elif d.kind == "overlap":
            out.append(f"modes {d.modes[0]} and {d.modes[1]}: their regions overlap{where} "
                       f"(a ball of radius {d.radius:.3g} of the box)")
        else:
            out.append(f"gap in the partition: no region covers the domain{where} "
                       f"(a ball of radius {d.radius:.3g} of the box)")
    return out


def _vehicle_defects(model: Any) -> list[str]:
    out = []
    ranges = {"mass": "m", "arm": "arm", "yaw_torque_coeff": "yaw_torque_coeff"}
    for name, key in ranges.items():
        value, (lo, hi) = getattr(model, name), QUADROTOR_RANGES[key]
        if value is not None and not lo <= value <= hi:
            out.append(f"{name} = {value!r} is outside [{lo:g}, {hi:g}]")
    lo, hi = QUADROTOR_RANGES["Jx"]
    if model.inertia is not None and not all(lo <= v <= hi for v in model.inertia):
        out.append(f"inertia {list(model.inertia)} is outside [{lo:g}, {hi:g}] kg m^2")
    for name in ("motor_time_constants", "motor_dead_times", "motor_gains"):
        values = getattr(model, name)
        if values is not None and not all(v >= 0 and _finite(v) for v in values):
            out.append(f"{name} {list(values)} must be finite and >= 0")
    if model.rotor_map is not None:
        out.extend(f"rotor_map: {d}" for d in _rotor_map_defects(model.rotor_map))
    return out


#: Model type -> the function listing its defects.
_CHECKS: dict[str, Callable[[Any], list[str]]] = {
    "quadrotor": _quadrotor_defects,
    "rotor_map": _rotor_map_defects,
    "pwa": _pwa_defects,
    "vehicle": _vehicle_defects,
}


def model_defects(model: Any) -> list[str]:
    """What is wrong with a model, one sentence each (empty when it passes).

    Every type's fields are finite by construction (the classes refuse
    non-finite arrays and :func:`read_json` non-finite numbers); on top of
    that:

    ``quadrotor``
        mass, gravity, inertias, arm and yaw coefficient within
        :data:`QUADROTOR_RANGES`.
    ``rotor_map``
        finite coefficients; PWM range within 0..65535 and voltage range
        within (0, 100] V, both with ``lo <= hi``; 1..16 motors; residual bounds
        finite and >= 0; a lag with ``0 < alpha <= 1``.
    ``pwa``
        ``0 < dt <= 10`` s; at most :data:`MAX_PWA_MODES` modes; every
        residual bound >= 0; the regions partition the domain box: no empty
        region, no overlap, no gap (:func:`ident.pwa.partition.partition_defects`).
    ``vehicle``
        mass, arm, yaw coefficient and inertias (those given) within
        :data:`QUADROTOR_RANGES`; motor lags, dead times and gains finite and
        >= 0; its rotor map as a ``rotor_map``.

    A registered type without a check of its own passes.
    """
    type_name = getattr(type(model), "model_type", None)
    check = _CHECKS.get(type_name)
    return [] if check is None else check(model)


def check_model(model: Any, source: str = "<model>") -> None:
    """Raise :class:`ModelFileError` naming every defect :func:`model_defects` finds."""
    defects = model_defects(model)
    if defects:
        type_name = getattr(type(model), "model_type", type(model).__name__)
        raise ModelFileError(f"{source}: {type_name} model refused: " + "; ".join(defects))
