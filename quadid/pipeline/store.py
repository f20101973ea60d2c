"""Content-addressed pipeline steps: interrupted runs keep finished steps, ``--resume`` reuses them.

Each step writes into its own folder of the run directory. The step's key is
the sha256 of its name, the package version, its options and the hashes of
everything it reads (input files' sha256, upstream steps' keys). A step's
folder is built under a temporary name and renamed into place when complete,
and its ``step.json`` marker (key, result, seconds) is written last, so an
interrupted step leaves nothing that looks finished.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ident.modelio import package_version

MARKER = "step.json"


def step_key(name: str, options: Mapping[str, Any], inputs: Mapping[str, str]) -> str:
    """The content address of a step: sha256 over name, version, options and input hashes."""
    doc = {"step": name, "version": package_version(), "options": options, "inputs": dict(sorted(inputs.items()))}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


@dataclass(frozen=True)
class StepResult:
    """What a finished step left: its folder, key, JSON result, time, and whether it was reused."""

    name: str
    folder: Path
    key: str
    result: dict[str, Any]
    seconds: float
    reused: bool


class RunStore:
    """The run directory, with one folder per step.

    Parameters
    ----------
    root
        The run directory (created).
    resume
        Reuse a step's folder when its marker holds the same key.
    """

    def __init__(self, root: Path, resume: bool = False) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.resume = resume

    def run(
        self,
        name: str,
        options: Mapping[str, Any],
        inputs: Mapping[str, str],
        work: Callable[[Path], dict[str, Any]],
    ) -> StepResult:
        """Run (or reuse) step ``name``; ``work(folder)`` writes its files and returns a JSON result."""
        key = step_key(name, options, inputs)
        folder = self.root / name
        marker = folder / MARKER
        if self.resume and marker.is_file():
            try:
                saved = json.loads(marker.read_text())
            except (OSError, json.JSONDecodeError):
                saved = {}
            if saved.get("key") == key:
                return StepResult(name, folder, key, saved["result"], saved["seconds"], True)
        partial = self.root / f".{name}.partial"
        shutil.rmtree(partial, ignore_errors=True)
        partial.mkdir(parents=True)
        start = time.perf_counter()
        result = work(partial)
        seconds = time.perf_counter() - start
        shutil.rmtree(folder, ignore_errors=True)
        partial.rename(folder)
        (folder / MARKER).write_text(json.dumps(
            {"step": name, "key": key, "seconds": seconds, "result": result}, indent=2, default=str) + "\n")
        return StepResult(name, folder, key, result, seconds, False)
