"""Content-addressed pipeline steps: interrupted runs keep finished steps, ``--resume`` reuses them.

Each step writes into its own folder of the run directory. The step's key is
the sha256 of its name, the package version, its options and everything it
reads (input files' sha256 in the order they are used, upstream steps' keys).
A step is built in a temporary folder; its ``step.json`` marker (key, result,
seconds, and the sha256 of every file the step wrote) is written there last,
and only then is the folder renamed into place, so an interrupted step leaves
nothing that looks finished. A step is reused only when its marker holds the
same key and every file it lists is still there with the same bytes (a
truncated picture or a changed model is recomputed, never trusted; files
the step did not write are ignored, never read).

Only JSON (and the step's own Parquet, PNG and CSV outputs) is ever read back
from a run folder: nothing there is unpickled or executed.

The run folder is locked (``fcntl.flock`` on ``<run>/.lock``) while a run
writes it: a second run into the same folder fails at once with a clear
error instead of mixing its steps with the first one's.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import shutil
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

from ident.errors import IdentError
from ident.modelio import file_sha256, package_version

MARKER = "step.json"
LOCK = ".lock"


class RunFolderBusy(IdentError):
    """Another run holds the lock of the run folder."""


def step_key(name: str, options: Mapping[str, Any], inputs: Mapping[str, Any]) -> str:
    """The content address of a step: sha256 over name, version, options and inputs.

    ``inputs`` maps a role to what fills it: a sha256, a key of an upstream
    step, or a list of them in the order the step uses them (order matters:
    it decides, e.g., which log is held back).
    """
    doc = {"step": name, "version": package_version(), "options": options, "inputs": dict(inputs)}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


def folder_files(folder: Path) -> dict[str, str]:
    """``{relative path: sha256}`` of every file under ``folder`` but the marker."""
    return {p.relative_to(folder).as_posix(): file_sha256(p)
            for p in sorted(folder.rglob("*")) if p.is_file() and p.name != MARKER}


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
    """The run directory, with one folder per step; locked while open.

    Parameters
    ----------
    root
        The run directory (created).
    resume
        Reuse a step's folder when its marker holds the same key and its files are intact.

    Raises
    ------
    RunFolderBusy
        If another run holds the folder's lock.
    """

    def __init__(self, root: Path, resume: bool = False) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.resume = resume
        self._lock = open(self.root / LOCK, "a+")  # noqa: SIM115 - held until close()
        try:
            fcntl.flock(self._lock.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._lock.close()
            raise RunFolderBusy(f"{self.root}: another quadid run is writing this folder; wait for it to "
                                "finish or give another --out") from None

    def close(self) -> None:
        """Release the folder's lock."""
        if not self._lock.closed:
            fcntl.flock(self._lock.fileno(), fcntl.LOCK_UN)
            self._lock.close()

    def __enter__(self) -> RunStore:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    def _finished(self, folder: Path, key: str) -> dict[str, Any] | None:
        """The marker of a finished, intact step with this key, or ``None``."""
        try:
            saved = json.loads((folder / MARKER).read_text(encoding="utf-8"))
        except (OSError, ValueError, RecursionError):
            return None
        if not isinstance(saved, dict) or saved.get("key") != key or not isinstance(saved.get("result"), dict):
            return None
        files = saved.get("files")
        if not isinstance(files, dict):
            return None
        for name, sha in files.items():
            path = folder / name
            if ".." in Path(name).parts or Path(name).is_absolute() or not path.is_file() or file_sha256(path) != sha:
                return None
        return saved

    def run(
        self,
        name: str,
        options: Mapping[str, Any],
        inputs: Mapping[str, Any],
        work: Callable[[Path], dict[str, Any]],
    ) -> StepResult:
        """Run (or reuse) step ``name``; ``work(folder)`` writes its files and returns a JSON result."""
        key = step_key(name, options, inputs)
        folder = self.root / name
        if self.resume:
            saved = self._finished(folder, key)
            if saved is not None:
                return StepResult(name, folder, key, saved["result"], float(saved.get("seconds", 0.0)), True)
        partial = self.root / f".{name}.partial"
        shutil.rmtree(partial, ignore_errors=True)
        partial.mkdir(parents=True)
        start = time.perf_counter()
        result = work(partial)
        seconds = time.perf_counter() - start
        marker = {"step": name, "key": key, "seconds": seconds, "result": result, "files": folder_files(partial)}
        (partial / MARKER).write_text(json.dumps(marker, indent=2, default=str) + "\n")
        shutil.rmtree(folder, ignore_errors=True)
        partial.rename(folder)
        return StepResult(name, folder, key, result, seconds, False)
