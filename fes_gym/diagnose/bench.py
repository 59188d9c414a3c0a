"""The benchmark's diagnosis section: ``python -m fes_gym.diagnose`` on a 1-hour recording against the 5-minute,
1 GB budget, and on a 90 s recording of the same leg and effect in the same run (each in a fresh process, as a
user runs it: wall time and peak resident memory of that process, after an untimed run that compiles the
kernels or loads their cache)."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import fes_gym
from fes_gym.diagnose.generator import draw_effect, make_case, write_case
from fes_gym.subjects import load_subject

LONG_BUDGET_S = 300.0  # a session's diagnosis: 5 minutes ...
LONG_BUDGET_BYTES = 2**30  # ... and 1 GiB of memory on this machine


def _run_command(csv: Path, out: Path) -> tuple[float, float]:
    """Wall time (s) and peak resident memory (bytes) of ``python -m fes_gym.diagnose csv --out out``."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(Path(fes_gym.__file__).parents[1]),
                                                                    os.environ.get("PYTHONPATH")])))
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "fes_gym.diagnose", str(csv), "--out", str(out)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)  # this child's own peak RSS (ru_maxrss: KiB on Linux)
    wall = time.perf_counter() - t0
    err = proc.stderr.read().decode(errors="replace")
    proc.stderr.close()
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"diagnose {csv.name} failed: {err.strip().splitlines()[-1:]}")
    return wall, usage.ru_maxrss * 1024.0


def section(quick: bool = False) -> dict:
    """{"title", "rows"}: a long recording's diagnosis against the budget, and the 90 s one beside it."""
    long_s = 700.0 if quick else 3600.0
    leg = load_subject("S6L")
    measured = {}
    with tempfile.TemporaryDirectory() as tmp:
        for duration in (10.0, 90.0, long_s):  # 10 s, untimed: compiles the kernels or loads their cache
            rng = np.random.default_rng(11)
            case = make_case(rng, leg, [draw_effect(rng, "force_capacity_shift", "fcm_only")], duration)
            csv = Path(tmp) / f"rec_{duration:g}.csv"
            write_case(case, csv, Path(tmp) / f"truth_{duration:g}.json")
            measured[duration] = _run_command(csv, Path(tmp) / f"out_{duration:g}")
    (w_short, m_short), (w_long, m_long) = measured[90.0], measured[long_s]
    return {
        "title": "Diagnosis of a long recording (python -m fes_gym.diagnose, S6L, force capacity shift, 100 Hz; "
                 "a fresh process each, default threads)",
        "rows": [
            (f"{long_s:g} s recording ({int(long_s * 100) + 1:,} samples): wall time", f"{w_long:.0f} s",
             f"<= {LONG_BUDGET_S:g} s"),
            (f"{long_s:g} s recording: peak resident memory", f"{m_long / 2**20:.0f} MiB",
             f"<= {LONG_BUDGET_BYTES / 2**20:g} MiB"),
            ("90 s recording (the diagnosis benchmark's length): wall time", f"{w_short:.1f} s", "baseline"),
            ("90 s recording: peak resident memory", f"{m_short / 2**20:.0f} MiB", "baseline"),
            (f"wall time {long_s:g} s / 90 s ({long_s / 90:.0f}x the samples)", f"{w_long / w_short:.1f} x", ""),
        ],
    }
