#!/usr/bin/env python3
"""Makes step_test.csv, the recorded step test of the README's worked example.

The "heater" is Quell's FOPDT plant FMU with K = 2 degC per % valve, T = 10 s and a dead
time of 1 s (temperatures above ambient, the valve at 0 % before the test). The valve steps
from 0 to 20 % at t = 10 s; the sensor adds uniform noise of +-0.2 degC (a fixed seed),
sampled every 0.1 s for 120 s. Run from the repository root after scripts/package.sh:

    python3 examples/heater/make_step_test.py
"""

import pathlib
import random
import subprocess
import tempfile

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent.parent


def main() -> None:
    rng = random.Random(20261216)
    with tempfile.TemporaryDirectory() as tmp:
        table = pathlib.Path(tmp) / "input.csv"
        rows = ["time,u,n"]
        for k in range(1201):
            t = 0.1 * k
            u = 20.0 if t >= 10.0 - 1e-9 else 0.0
            rows.append(f"{t!r},{u!r},{rng.uniform(-0.2, 0.2)!r}")
        table.write_text("\n".join(rows) + "\n")
        subprocess.run(
            [
                str(ROOT / "target/release/quell"), "--quiet", "simulate",
                str(ROOT / "target/fmus/FopdtPlant.fmu"),
                "--set", "K=2", "--set", "T=10", "--set", "theta=1",
                "--input", str(table), "--start", "0", "--stop", "120", "--step", "0.1",
                "--record", "u,y_measured", "--out", str(HERE / "step_test.csv"),
            ],
            check=True,
        )


if __name__ == "__main__":
    main()
