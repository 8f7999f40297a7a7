"""Start-up time of ``fv``: how long ``fv --help`` and ``fv extract --help`` take, beside a
bare interpreter measured in the same run.

Run: ``python tests/benchmarks/bench_cli.py [--repeats 15] [--out tests/benchmarks/results]``.
Prints a table and writes ``cli.json``.

Each case is a fresh ``python`` process (``sys.executable``), timed wall-clock from start to
exit; the figure is the median of ``--repeats`` runs, the cases interleaved so that a busy
spell on this machine (other processes share its cores) falls on all of them alike. The
ratio is a case's median over the median of ``python -c pass``, the peer: what ``fv`` adds to
the interpreter's own start-up. Target: under 0.3 s for both help cases.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

from fv_vision.output import write_json

REPO = Path(__file__).resolve().parents[2]
LIMIT_S = 0.3
CASES = {
    "python -c pass": ["-c", "pass"],
    "fv --help": ["-m", "fv_bim.cli", "--help"],
    "fv extract --help": ["-m", "fv_bim.cli", "extract", "--help"],
}
PEER = "python -c pass"


def run_once(args: list[str]) -> float:
    started = time.perf_counter()
    subprocess.run([sys.executable, *args], check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - started


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--out", type=Path, default=REPO / "tests" / "benchmarks" / "results")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for case in CASES.values():  # warm the file cache and the bytecode once, untimed
        run_once(case)
    times: dict[str, list[float]] = {name: [] for name in CASES}
    for _ in range(args.repeats):
        for name, case in CASES.items():
            times[name].append(run_once(case))
    peer = statistics.median(times[PEER])
    rows = []
    for name, seconds in times.items():
        median = statistics.median(seconds)
        rows.append(
            {
                "case": name,
                "median_s": median,
                "min_s": min(seconds),
                "max_s": max(seconds),
                "ratio_to_peer": median / peer,
                "limit_s": None if name == PEER else LIMIT_S,
                "runs_s": seconds,
            }
        )
    results = {
        "machine": {
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "load_average": os.getloadavg(),
        },
        "repeats": args.repeats,
        "peer": PEER,
        "cases": rows,
    }

    print(
        f"{'case':<20} {'median s':>9} {'min s':>7} {'max s':>7} {'x peer':>7} {'limit':>6}  verdict"
    )
    for row in rows:
        limit = row["limit_s"]
        verdict = "" if limit is None else ("ok" if row["median_s"] < limit else "TOO SLOW")
        print(
            f"{row['case']:<20} {row['median_s']:>9.3f} {row['min_s']:>7.3f} {row['max_s']:>7.3f} "
            f"{row['ratio_to_peer']:>7.2f} {'' if limit is None else f'{limit:.1f}':>6}  {verdict}"
        )
    write_json(args.out / "cli.json", results)
    print(f"\nwrote {args.out / 'cli.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
