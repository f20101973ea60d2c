"""End-to-end time of ``quadid run`` on the shipped sample logs, each step's share, memory per log.

Usage: ``python -m benchmarks.pipeline [--workers N] [LOG...]`` (from the repository root).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from quadid.cli.run import NOMINAL, PAPER, SAMPLE_LOGS
from quadid.pipeline.run import RunOptions, run_pipeline


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("logs", nargs="*", default=list(SAMPLE_LOGS))
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        doc = run_pipeline(RunOptions(logs=tuple(args.logs), out=Path(tmp) / "run", nominal=NOMINAL, paper=PAPER,
                                      workers=args.workers))
        wall = time.perf_counter() - start
    print(f"quadid run on {len(args.logs)} log(s), {args.workers} worker(s): {wall:.1f} s wall")
    print(f"{'step':<12} {'seconds':>8} {'share':>7}")
    for step in doc["steps"]:
        print(f"{step['name']:<12} {step['seconds']:8.2f} {100 * step['seconds'] / wall:6.1f} %")
    print(f"{'log':<28} {'rows':>8} {'peak RSS MB':>12}")
    for log in doc["logs"]:
        rows = sum(s["rows"] for s in log["summary"]["streams"])
        print(f"{Path(log['path']).name:<28} {rows:8d} {log['peak_rss_mb']:12.0f}")
    print(f"{'verdict':<9} {'time s':>7}  model | controller | monitor")
    for v in doc["verify"]["verdicts"]:
        print(f"{v['verdict']:<9} {v['time_s']:7.2f}  {v['model']} | {v['controller']} | {v['monitor']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
