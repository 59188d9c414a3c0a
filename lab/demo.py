"""``make demo`` (first part): simulate the default protocol on S6L, then synthesise the paper's three
strategies for S6L, writing each CSV and figure under results/demo/ (``make demo`` then runs
``evaluate.py``).

The default protocol (10 s at 100 Hz, 20 Hz pulses): a quadriceps ramp 0 -> 350 us over 1 s from
t = 0.5 s, held to 4.5 s; a hamstrings burst of 250 us from 5 to 6 s that flexes the knee past rest; then a
co-contraction (quadriceps 250 us, hamstrings 200 us) from 7 to 9 s.
"""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

import numpy as np

from fes_gym.cli.common import ArgumentParser, run
from fes_gym.io import write_protocol
from fes_gym.synthesize import main as synthesize_main

RESULTS = Path("results/demo")


def default_protocol(duration_s: float = 10.0, dt_s: float = 0.01) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.round(np.arange(0.0, duration_s + dt_s / 2, dt_s), 10)
    ramp = np.clip((t - 0.5) / 1.0, 0.0, 1.0) * 350.0
    pw_q = np.where(t < 4.5, ramp, 0.0)
    pw_q = np.where((t >= 7.0) & (t < 9.0), 250.0, pw_q)
    pw_h = np.where((t >= 5.0) & (t < 6.0), 250.0, 0.0)
    pw_h = np.where((t >= 7.0) & (t < 9.0), 200.0, pw_h)
    return t, np.round(pw_q), pw_h


def main(argv=None) -> int:
    ArgumentParser(prog="python -m lab.demo", description="Simulate the default protocol on S6L and synthesise "
                   "the paper's three strategies into results/demo/").parse_args(argv)
    RESULTS.mkdir(parents=True, exist_ok=True)
    t, pw_q, pw_h = default_protocol()
    protocol = write_protocol(RESULTS / "protocol_default.csv", t, pw_q, pw_h,
                              metadata={"subject": "S6L", "frequency_hz": "20",
                                        "notes": "lab.demo default protocol"})
    # the command line's main, without importing fes_gym.simulate (that would rebind fes_gym.simulate, the function)
    simulate_main = runpy.run_module("fes_gym.simulate")["main"]
    status = simulate_main([str(protocol), "--subject", "S6L", "--out", str(RESULTS / "simulation_S6L.csv"),
                            "--plot", str(RESULTS / "simulation_S6L.png")])
    for strategy in ("1", "2", "3"):
        name = RESULTS / f"strategy{strategy}_S6L"
        status = status or synthesize_main(["--strategy", strategy, "--subject", "S6L", "--out", f"{name}.csv",
                                            "--plot", f"{name}.png"])
    return status


if __name__ == "__main__":
    sys.exit(run(main, prog="python -m lab.demo"))
