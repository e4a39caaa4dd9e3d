"""Run every benchmark in this folder and collect their results.

Usage: ``python benchmarks/run_all.py [--only NAME ...]``. Each ``bench_<name>.py`` writes
``benchmarks/results/<name>.json`` and ``.md``; this script runs them in turn (each in its own
process, so one's imports and threads do not colour another's timings) and writes
``benchmarks/results/README.md`` indexing them with the machine they ran on.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{platform.system()} {platform.machine()}, {os.cpu_count()} cores ({cpu}), Python {platform.python_version()}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", default=None, help="benchmark names, e.g. sensing identify")
    args = parser.parse_args()
    scripts = sorted(HERE.glob("bench_*.py"))
    if args.only:
        scripts = [s for s in scripts if s.stem.removeprefix("bench_") in args.only]
    RESULTS.mkdir(exist_ok=True)
    failed = []
    for script in scripts:
        t0 = time.perf_counter()
        print(f"== {script.stem}", flush=True)
        rc = subprocess.call([sys.executable, str(script)], cwd=HERE.parent)
        print(f"== {script.stem}: exit {rc} in {time.perf_counter() - t0:.1f} s", flush=True)
        if rc:
            failed.append(script.stem)
    lines = ["# Benchmark results", "", f"Machine: {machine()}", "",
             "Made by `python benchmarks/run_all.py`; each file below comes from `benchmarks/<name>.py`.", ""]
    for md in sorted(RESULTS.glob("*.md")):
        if md.name != "README.md":
            lines.append(f"- [{md.stem}]({md.name})")
    (RESULTS / "README.md").write_text("\n".join(lines) + "\n")
    if failed:
        print(f"failed: {failed}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
