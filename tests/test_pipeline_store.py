"""Content-addressed pipeline steps: reuse on --resume, nothing half-done left looking finished."""

from __future__ import annotations

from pathlib import Path

import pytest

from quadid.pipeline.store import MARKER, RunStore


def _writer(text: str, calls: list[str]):
    def work(folder: Path) -> dict:
        calls.append(text)
        (folder / "out.txt").write_text(text)
        return {"text": text}

    return work


def test_resume_reuses_only_steps_with_the_same_inputs(tmp_path: Path) -> None:
    calls: list[str] = []
    first = RunStore(tmp_path).run("a", {"k": 1}, {"log": "sha-1"}, _writer("one", calls))
    assert not first.reused and (first.folder / "out.txt").read_text() == "one"
    store = RunStore(tmp_path, resume=True)
    again = store.run("a", {"k": 1}, {"log": "sha-1"}, _writer("two", calls))
    assert again.reused and again.result == {"text": "one"} and calls == ["one"]
    changed = store.run("a", {"k": 1}, {"log": "sha-2"}, _writer("three", calls))
    assert not changed.reused and (changed.folder / "out.txt").read_text() == "three"
    no_resume = RunStore(tmp_path).run("a", {"k": 1}, {"log": "sha-2"}, _writer("four", calls))
    assert not no_resume.reused


def test_an_interrupted_step_leaves_the_finished_ones_and_no_marker(tmp_path: Path) -> None:
    calls: list[str] = []
    RunStore(tmp_path).run("a", {}, {}, _writer("done", calls))

    def crash(folder: Path) -> dict:
        (folder / "partial.txt").write_text("half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        RunStore(tmp_path).run("b", {}, {}, crash)
    assert (tmp_path / "a" / MARKER).is_file() and not (tmp_path / "b").exists()
    resumed = RunStore(tmp_path, resume=True)
    assert resumed.run("a", {}, {}, _writer("x", calls)).reused
    b = resumed.run("b", {}, {}, _writer("b", calls))
    assert not b.reused and sorted(p.name for p in b.folder.iterdir()) == ["out.txt", MARKER]
