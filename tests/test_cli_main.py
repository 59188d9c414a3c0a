"""``kneefes``: one table of subcommands, its help before any heavy import, one-line usage errors."""

from __future__ import annotations

import subprocess
import sys

import pytest

from fes_gym.cli.main import SUBCOMMANDS, main


def test_help_lists_every_subcommand_without_importing_the_numerical_stack():
    code = ("import sys; from fes_gym.cli.main import main; main(['--help']); "
            "print(sorted(m for m in ('numba', 'scipy', 'torch', 'matplotlib', 'fes_gym.simulator') "
            "if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.rstrip().endswith("[]")
    assert all(f"  {name} " in done.stdout for name in SUBCOMMANDS)


@pytest.mark.parametrize("name", list(SUBCOMMANDS))
def test_every_subcommand_answers_help_under_its_own_name(name, capsys):
    with pytest.raises(SystemExit) as stop:
        main([name, "--help"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.startswith(f"usage: kneefes {name} ")


def test_unknown_or_missing_subcommand_is_one_line_and_exit_2(capsys):
    assert main(["simulat"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown subcommand 'simulat'" in err
    assert main([]) == 2


@pytest.mark.slow
def test_a_subcommand_runs_the_same_command_as_its_alias(tmp_path):
    protocol = tmp_path / "p.csv"
    protocol.write_text("time_s,pw_quadriceps_us\n" + "".join(f"{k / 100:.2f},{300 if k < 50 else 0}\n"
                                                             for k in range(101)), encoding="utf-8")
    assert main(["simulate", str(protocol), "--subject", "S6L", "--out", str(tmp_path / "k.csv")]) == 0
    alias = subprocess.run([sys.executable, "-m", "fes_gym.simulate", str(protocol), "--subject", "S6L",
                            "--out", str(tmp_path / "m.csv")],
                           capture_output=True, text=True, check=False)
    assert alias.returncode == 0, alias.stderr
    assert (tmp_path / "k.csv").read_text() == (tmp_path / "m.csv").read_text()
    assert main(["simulate", str(tmp_path / "missing.csv"), "--out", str(tmp_path / "x.csv")]) == 2


def test_library_errors_are_the_library_s_own():
    from fes_gym.errors import SolveFailed
    from fes_gym.synthesis import SynthesisFailed

    assert issubclass(SynthesisFailed, SolveFailed)
    assert not any("cli" in cls.__module__ for cls in SynthesisFailed.__mro__)
