"""Content-addressed pipeline steps: reuse on --resume, nothing half-done or damaged trusted, one run per folder."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from quadid.pipeline.run import verify_commands
from quadid.pipeline.store import MARKER, RunFolderBusy, RunStore


def _writer(text: str, calls: list[str]):
    def work(folder: Path) -> dict:
        calls.append(text)
        (folder / "out.txt").write_text(text)
        return {"text": text}

    return work


def test_resume_reuses_only_steps_with_the_same_inputs(tmp_path: Path) -> None:
    calls: list[str] = []
    with RunStore(tmp_path) as store:
        first = store.run("a", {"k": 1}, {"log": "sha-1"}, _writer("one", calls))
    assert not first.reused and (first.folder / "out.txt").read_text() == "one"
    with RunStore(tmp_path, resume=True) as store:
        again = store.run("a", {"k": 1}, {"log": "sha-1"}, _writer("two", calls))
        assert again.reused and again.result == {"text": "one"} and calls == ["one"]
        changed = store.run("a", {"k": 1}, {"log": "sha-2"}, _writer("three", calls))
        assert not changed.reused and (changed.folder / "out.txt").read_text() == "three"
        reordered = store.run("a", {"k": 1}, {"logs": ["sha-2", "sha-1"]}, _writer("four", calls))
        assert not reordered.reused
        assert not store.run("a", {"k": 1}, {"logs": ["sha-1", "sha-2"]}, _writer("five", calls)).reused
    with RunStore(tmp_path) as store:
        assert not store.run("a", {"k": 1}, {"logs": ["sha-1", "sha-2"]}, _writer("six", calls)).reused


def test_an_interrupted_step_leaves_the_finished_ones_and_no_marker(tmp_path: Path) -> None:
    calls: list[str] = []
    with RunStore(tmp_path) as store:
        store.run("a", {}, {}, _writer("done", calls))

    def crash(folder: Path) -> dict:
        (folder / "partial.txt").write_text("half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt), RunStore(tmp_path) as store:
        store.run("b", {}, {}, crash)
    assert (tmp_path / "a" / MARKER).is_file() and not (tmp_path / "b").exists()
    with RunStore(tmp_path, resume=True) as store:
        assert store.run("a", {}, {}, _writer("x", calls)).reused
        b = store.run("b", {}, {}, _writer("b", calls))
    assert not b.reused and sorted(p.name for p in b.folder.iterdir()) == ["out.txt", MARKER]


def test_a_damaged_file_of_a_finished_step_is_not_trusted(tmp_path: Path) -> None:
    """A truncated picture (or any changed file) makes --resume recompute the step."""
    png = b"\x89PNG\r\n\x1a\n" + bytes(range(200))

    def picture(folder: Path) -> dict:
        (folder / "fig.png").write_bytes(png)
        return {"plot": "fig.png"}

    with RunStore(tmp_path) as store:
        store.run("plot", {}, {}, picture)
    (tmp_path / "plot" / "fig.png").write_bytes(png[:50])
    with RunStore(tmp_path, resume=True) as store:
        again = store.run("plot", {}, {}, picture)
    assert not again.reused and (again.folder / "fig.png").read_bytes() == png
    (tmp_path / "plot" / MARKER).write_text("[" * 100_000)          # an unreadable marker: not finished
    with RunStore(tmp_path, resume=True) as store:
        assert not store.run("plot", {}, {}, picture).reused


def test_a_second_run_into_the_same_folder_is_refused(tmp_path: Path) -> None:
    with RunStore(tmp_path):
        with pytest.raises(RunFolderBusy, match="another quadid run is writing this folder"):
            RunStore(tmp_path)
        res = subprocess.run([sys.executable, "-m", "quadid.cli", "run", "--out", str(tmp_path)],
                             capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1])
    assert res.returncode == 1 and "another quadid run" in res.stderr and len(res.stderr.splitlines()) == 1
    with RunStore(tmp_path):                                          # released: free again
        pass


def test_commands_survive_spaces_and_shell_syntax(tmp_path: Path) -> None:
    """``bash verify/commands.txt`` passes every path as one word and runs nothing of its own."""
    run = tmp_path / "r $(touch INJECTED) `touch INJECTED2`"
    (run / "verify").mkdir(parents=True)
    nominal = tmp_path / "my models; touch INJECTED3" / "nominal $HOME.json"
    script = run / "verify" / "commands.txt"
    script.write_text(verify_commands(str(nominal), "p=0.5:0.7,q=-0.8:-0.6", "p=0.25:0.35,q=-0.4:-0.3", 1.0))
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    fake = bin_dir / "quadid"                     # records the words it is given, one per line, and where
    fake.write_text('#!/bin/sh\npwd >> "$LOG"\nfor a in "$@"; do printf "%s\\n" "$a" >> "$LOG"; done\n'
                    'echo --- >> "$LOG"\n')
    fake.chmod(0o755)
    log = tmp_path / "argv.txt"
    env = {"PATH": f"{bin_dir}:/usr/bin:/bin", "LOG": str(log), "HOME": "/nowhere"}
    subprocess.run(["bash", str(script)], check=True, env=env, cwd=tmp_path)
    calls = [c.strip("\n").split("\n") for c in log.read_text().split("---\n") if c.strip()]
    assert len(calls) == 3
    assert all(c[0] == str(run) for c in calls)                    # run from the run folder itself
    assert calls[0][1:5] == ["verify", "vehicle/quadrotor-identified.json", "--rate-controller", "firmware-pid"]
    assert calls[1][1:6] == ["verify", "conformance/pwa-refined.json", "--controller", str(nominal), "--actuator"]
    assert calls[2][4] == "vehicle/quadrotor-identified.json" and "--lag-aware" in calls[2]
    assert "p=0.5:0.7,q=-0.8:-0.6" in calls[0]                    # the identified vehicle's initial set
    assert all("p=0.25:0.35,q=-0.4:-0.3" in c for c in calls[1:])  # the refined model's, inside its domain
    assert not any(tmp_path.rglob("INJECTED*"))
