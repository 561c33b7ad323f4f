"""Run time of ``fswmpc identify`` on a raw 500 Hz, 90 s step-test log (run by hand).

    python benchmarks/identify_speed.py [--timing MODE]

The log comes from the independent 1 kHz cell of the tests
(``tests/cell_logs.py``, the "mid" plant, ripple and noise, 46 speed and 16
z* steps: 90 s), written as one 500 Hz CSV; the command line is timed end to end
(reading, revolution averaging, fit, intervals), as a user runs it.
Target: under 60 s.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from cell_logs import PARAMETER_SETS, simulate_cell, write_uniform  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--timing", default="estimate")
    args = ap.parse_args()
    sig = simulate_cell(PARAMETER_SETS["mid"], seed=1, n_rpm=46, n_z=16)  # 90 s, the z* train held to its end
    with tempfile.TemporaryDirectory() as tmp:
        path = write_uniform(sig, Path(tmp) / "raw_500hz.csv", rate_hz=500.0, seed=1)
        rows = sum(1 for _ in path.open()) - 1
        t0 = time.perf_counter()
        out = subprocess.run(
            [sys.executable, "-m", "fswmpc", "identify", str(path), "--timing", args.timing],
            capture_output=True,
            text=True,
            check=False,
        )
        elapsed = time.perf_counter() - t0
    print(out.stdout.strip() or out.stderr.strip())
    print(f"\n{rows} rows ({sig['t'][-1]:.1f} s at 500 Hz), --timing {args.timing}: {elapsed:.1f} s (target < 60 s)")


if __name__ == "__main__":
    main()
