"""The synthesis command line: a replayable SPEC 5 pattern on success; one-line errors, exit 2 and no
file on bad input; exit 1 and no file when the solve fails."""

import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from fes_gym.cli.common import run
from fes_gym.io import read_protocol
from fes_gym.synthesis import strategies as S
from fes_gym.synthesize import PROG, main


def cli(argv):
    try:
        return run(main, argv, prog=PROG)
    except SystemExit as exc:  # argparse usage errors
        return exc.code


@pytest.mark.slow
def test_strategy1_writes_a_replayable_pattern_and_prints_criteria(tmp_path, capsys):
    out, fig = tmp_path / "p.csv", tmp_path / "p.png"
    assert cli(["--strategy", "1", "--subject", "S6L", "--out", str(out), "--plot", str(fig)]) == 0
    proto = read_protocol(out)
    assert proto.metadata["subject"] == "S6L" and proto.metadata["strategy"] == "strategy1"
    assert proto.t_s[-1] == pytest.approx(5.0) and 0 <= proto.pw_q_us.min() and proto.pw_h_us.max() <= 420
    assert fig.stat().st_size > 0
    printed = capsys.readouterr().out
    assert "nrmsd_pct" in printed and "e_mus" in printed
    replayed = tmp_path / "sim.csv"
    done = subprocess.run([sys.executable, "-m", "fes_gym.simulate", str(out), "--out", str(replayed)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert abs(read_protocol(replayed).knee_angle_deg[-1] - 30.0) < 1.0


@pytest.mark.parametrize("argv, words", [
    (["--strategy", "4", "--out", "X"], "strategy"),
    (["--strategy", "1", "--subject", "S99", "--out", "X"], "S99"),
    (["--strategy", "3", "--weighting", "2", "--out", "X"], "weighting"),
    (["--strategy", "1", "--weighting", "5", "--out", "X"], "weighting"),
    (["--strategy", "1", "--fcm", "strong", "--out", "X"], "fcm"),
    (["--strategy", "1", "--out", "no/such/folder/p.csv"], "folder"),
    (["--strategy", "1"], "--out"),
])
def test_bad_input_is_one_line_exit_2_and_no_file(tmp_path, capsys, monkeypatch, argv, words):
    monkeypatch.chdir(tmp_path)
    assert cli(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err and "Traceback" not in err
    assert not list(tmp_path.iterdir())


@pytest.mark.slow
def test_bad_input_from_a_real_process_has_no_traceback(tmp_path):
    done = subprocess.run([sys.executable, "-m", "fes_gym.synthesize", "--strategy", "2", "--subject", "nobody",
                           "--out", str(tmp_path / "p.csv")], capture_output=True, text=True)
    assert done.returncode == 2 and "Traceback" not in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())


def test_failed_solve_exits_1_and_writes_nothing(tmp_path, capsys, monkeypatch):
    def broken(fun, z0, **kwargs):
        return SimpleNamespace(x=np.full(len(z0), np.nan), status=0, message="forced failure", njev=1, nfev=1,
                               cost=np.nan)
    monkeypatch.setattr(S, "_least_squares", broken)
    out = tmp_path / "p.csv"
    assert cli(["--strategy", "1", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "failed" in err and "nothing written" in err
    assert not list(tmp_path.iterdir())


def test_a_solve_that_does_not_track_exits_1_and_writes_nothing(tmp_path, capsys):
    # a 30 N quadriceps cannot lift the shank to the quintic's 30 deg: the solve 'converges' at NRMSD ~54 %
    out = tmp_path / "p.csv"
    assert cli(["--strategy", "1", "--subject", "S6L", "--fcm", "30", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "NRMSD" in err and "above the 5 % accepted" in err
    assert "nothing written" in err
    assert not list(tmp_path.iterdir())
