"""Never destroy a user's data, never a traceback: the regressions of the hardening review, each run as an
outside check does: from another folder, the modules' own ``__main__`` (a subprocess with PYTHONPATH set where
it matters: overwritten inputs, unwritable folders, a committed model)."""

from __future__ import annotations

import contextlib
import json
import os
import stat
from pathlib import Path

import numpy as np
import pytest
from clitools import ROOT, command, one_line_error

from fes_gym.cli.common import Outputs, UsageError, run
from fes_gym.io import read_protocol, write_protocol
from fes_gym.subjects import SubjectError, load_subject

S6L_TOML = (ROOT / "fes_gym" / "subjects" / "S6L.toml").read_text(encoding="utf-8")


def protocol(folder: Path, name: str = "p.csv", seconds: float = 2.0, angle: bool = False, meta=None) -> Path:
    t = np.arange(round(seconds * 100) + 1) / 100
    pw = np.where((t > 0.3) & (t < 1.2), 300.0, 0.0)
    return write_protocol(folder / name, t, pw, knee_angle_deg=90.0 - 0.05 * pw if angle else None,
                          metadata={"subject": "S6L", **(meta or {})})


def snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


@pytest.mark.parametrize("form", ["same", "relative", "link"])
def test_simulate_refuses_to_overwrite_its_input(tmp_path, form):
    rec = protocol(tmp_path, "rec.csv", angle=True)
    before = rec.read_bytes()
    src, out = "rec.csv", "rec.csv"
    if form == "relative":
        (tmp_path / "sub").mkdir()
        out = "sub/../rec.csv"
    elif form == "link":
        (tmp_path / "link.csv").symlink_to(rec)
        src = "link.csv"
    done = command(src, "--subject", "S6L", "--out", out, cwd=tmp_path, module="fes_gym.simulate", outside=True)
    one_line_error(done, needle="is the input file")
    assert rec.read_bytes() == before


def _read_only(folder: Path) -> Path:
    folder.mkdir()
    folder.chmod(stat.S_IRUSR | stat.S_IXUSR | stat.S_IRGRP | stat.S_IXGRP)
    return folder


@pytest.mark.parametrize("where", ["read_only", "file_in_the_way", "missing"])
def test_unwritable_output_folders_are_one_line_and_leave_nothing(tmp_path, where):
    protocol(tmp_path, "rec.csv", seconds=4.0, angle=True)
    if where == "read_only":
        target = _read_only(tmp_path / "ro")
    elif where == "file_in_the_way":
        target = tmp_path / "blocker"
        target.write_text("x")
    else:
        target = tmp_path / "missing"
    before = snapshot(tmp_path)
    runs = [command("rec.csv", "--out", str(target / "sim.csv"), cwd=tmp_path, module="fes_gym.simulate",
                    outside=True),
            command("rec.csv", "--out", str(target / "diag"), cwd=tmp_path, module="fes_gym.diagnose"),
            command(str(target / "g.csv"), "t.json", "--duration", "5", cwd=tmp_path,
                    module="fes_gym.diagnose.generator")]
    for done in runs:
        one_line_error(done)
    assert snapshot(tmp_path) == before and not (tmp_path / "t.json").exists()
    assert not target.is_dir() or not any(target.iterdir())


def test_a_failing_plot_leaves_no_csv(tmp_path):
    protocol(tmp_path)
    _read_only(tmp_path / "ro")
    one_line_error(command("p.csv", "--out", "s.csv", "--plot", "ro/s.png", cwd=tmp_path, module="fes_gym.simulate"),
                   needle="--plot ro/s.png")
    one_line_error(command("p.csv", "--out", "s.csv", "--plot", "s.xyz", cwd=tmp_path, module="fes_gym.simulate"),
                   needle="unknown format")
    assert not (tmp_path / "s.csv").exists()


@pytest.mark.parametrize("argv, needle", [
    (["--leg", "S99X"], "unknown subject 'S99X'"),
    (["--duration", "0"], "--duration"),
    (["--duration", "-5"], "--duration"),
    (["--duration", "nan"], "--duration"),
    (["--seed", "-1"], "--seed"),
    (["--out-folder-missing"], "does not exist"),
])
def test_generator_refuses_bad_arguments(tmp_path, argv, needle):
    csv, truth = "g.csv", "t.json"
    if argv == ["--out-folder-missing"]:
        argv, truth = [], "nowhere/t.json"
    one_line_error(command(csv, truth, *argv, cwd=tmp_path, module="fes_gym.diagnose.generator"), needle=needle)
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("argv, needle", [
    (["--hyperparams", "batch_size:-1"], "batch_size: must be a whole number >= 1, got -1"),
    (["--hyperparams", "ent_coef:nan"], "ent_coef: must be a finite number or auto, got nan"),
    (["--hyperparams", "target_entropy:nan"], "target_entropy"),
    (["--init-from", "garbage.zip"], "--init-from garbage.zip: not a sac model"),
    (["--env-wrapper", "fes_gym.cli.common.Outputs"], "is not a gymnasium.Wrapper class"),
    (["--max-minutes", "nan"], "--max-minutes"),
    (["--name", "a/b"], "--name"),
])
def test_train_refuses_bad_options_before_training(tmp_path, argv, needle):
    (tmp_path / "garbage.zip").write_bytes(b"PK not really")
    done = command("--algo", "sac", "--timesteps", "10", "--out-dir", "m", "--tb-dir", "tb", *argv, cwd=tmp_path,
                   script="train.py")
    one_line_error(done, needle=needle)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["garbage.zip"]


def test_train_never_replaces_a_named_model_unless_told(tmp_path):
    (tmp_path / "m").mkdir()
    (tmp_path / "m" / "x.zip").write_bytes(b"the committed model")
    done = command("--algo", "ppo", "--timesteps", "10", "--out-dir", "m", "--name", "x", "--tb-dir", "tb",
                   cwd=tmp_path, script="train.py", outside=True)
    one_line_error(done, needle="pass --replace")
    assert (tmp_path / "m" / "x.zip").read_bytes() == b"the committed model"


def test_train_default_output_is_a_fresh_run_folder(tmp_path, monkeypatch):
    import train

    monkeypatch.setattr(train, "RUNS_DIR", tmp_path / "runs")
    args = train.parse_args(["--algo", "sac", "--name", "x"])
    with Outputs() as outputs:
        first = train._out_dir(args, outputs)
        second = train._out_dir(args, outputs)
    assert first != second and first.parent == second.parent == tmp_path / "runs" and first.name.startswith("x_")


@pytest.mark.parametrize("fcm", ["1e20", "1e-9", "nan"])
def test_fcm_outside_the_physical_range_is_refused(tmp_path, fcm):
    protocol(tmp_path)
    done = command("p.csv", "--fcm", fcm, "--out", "s.csv", cwd=tmp_path, module="fes_gym.simulate")
    one_line_error(done, needle="--fcm must be a force in N within [10, 5000]")
    assert not (tmp_path / "s.csv").exists()


@pytest.mark.parametrize("edit, needle", [
    (lambda s: s.replace('name = "S6L"', 'name = "../evil"'), "key 'name' = '../evil'"),
    (lambda s: s.replace("mass_kg = 50.0", "mass_kg = 1e-9"), "key 'mass_kg' = 1e-09: must be in [10, 300] kg"),
])
def test_bad_leg_files_are_refused_at_load(tmp_path, edit, needle):
    leg = tmp_path / "leg.toml"
    leg.write_text(edit(S6L_TOML), encoding="utf-8")
    with pytest.raises(SubjectError, match=needle.replace("[", r"\[").replace("(", r"\(")):
        load_subject(leg)
    protocol(tmp_path)
    one_line_error(command("p.csv", "--subject", "leg.toml", "--out", "s.csv", cwd=tmp_path,
                           module="fes_gym.simulate"), needle=needle)


def test_a_leg_file_with_a_utf8_bom_is_accepted(tmp_path):
    leg = tmp_path / "bom.toml"
    leg.write_bytes(b"\xef\xbb\xbf" + S6L_TOML.encode("utf-8"))
    assert load_subject(leg).quadriceps.fcm_n == load_subject("S6L").quadriceps.fcm_n


def test_a_protocol_too_long_to_integrate_is_refused_before_allocating(tmp_path):
    (tmp_path / "p.csv").write_text("time_s,pw_quadriceps_us\n0,0\n1e12,100\n", encoding="utf-8")
    err = one_line_error(command("p.csv", "--subject", "S6L", "--out", "s.csv", cwd=tmp_path,
                                 module="fes_gym.simulate"), needle="GiB")
    assert "1e+12 s" in err and not (tmp_path / "s.csv").exists()


def test_results_outside_physical_ranges_are_failures(rng):
    from fes_gym.simulator import check_physical, simulate

    t = np.arange(101) / 100
    res = simulate(load_subject("S6L"), t, np.full(t.size, 300.0))
    check_physical(res, "ok")  # a plain result passes
    res.theta_deg[50] = 1.5e6
    with pytest.raises(ValueError, match=r"knee angle 1\.5e\+06 deg at t = 0\.5 s is outside the physical range"):
        check_physical(res, "p.csv")
    res.theta_deg[50] = np.nan
    with pytest.raises(ValueError, match="outside the physical range"):
        check_physical(res, "p.csv")


@pytest.mark.parametrize("t0_s, dt_s, n", [(99990.0, 0.01, 300), (1000.0, 0.001, 2000)])
def test_times_are_written_with_enough_digits_to_read_back(tmp_path, t0_s, dt_s, n):
    t = t0_s + np.arange(n) * dt_s
    path = write_protocol(tmp_path / "p.csv", t, np.zeros(n), knee_angle_deg=np.full(n, 90.0))
    back = read_protocol(path)
    assert np.max(np.abs(back.t_s - t)) < 1e-9 * max(t0_s, 1.0) + 1e-12 * t[-1]


def test_every_file_a_command_writes_reads_back(tmp_path):
    protocol(tmp_path, meta={"frequency_hz": "20"})
    assert command("p.csv", "--out", "s.csv", cwd=tmp_path, module="fes_gym.simulate").returncode == 0
    sim = read_protocol(tmp_path / "s.csv")
    again = command("s.csv", "--out", "s2.csv", cwd=tmp_path, module="fes_gym.simulate")
    assert again.returncode == 0, again.stderr
    assert np.allclose(read_protocol(tmp_path / "s2.csv").knee_angle_deg, sim.knee_angle_deg, atol=1e-5)
    assert command("g.csv", "t.json", "--duration", "4", cwd=tmp_path,
                   module="fes_gym.diagnose.generator").returncode == 0
    assert read_protocol(tmp_path / "g.csv").knee_angle_deg is not None
    assert json.loads((tmp_path / "t.json").read_text(encoding="utf-8"))["subject"] == "S6L"
    mode = stat.S_IMODE((tmp_path / "s.csv").stat().st_mode)
    assert mode == 0o666 & ~_umask(), oct(mode)  # the user's umask, not mkstemp's 0600


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_pw_above_the_limit_shows_its_digits(tmp_path):
    (tmp_path / "p.csv").write_text("time_s,pw_quadriceps_us\n0,0\n0.01,420.0001\n", encoding="utf-8")
    err = one_line_error(command("p.csv", "--subject", "S6L", "--out", "s.csv", cwd=tmp_path,
                                 module="fes_gym.simulate"), needle="420.0001 us exceeds PW_max = 420 us")
    assert ":3:2" in err


@pytest.mark.parametrize("word, on", [("yes", True), ("on (SPEC defaults)", True), ("no", False), ("off", False)])
def test_fatigue_metadata_words(tmp_path, word, on):
    protocol(tmp_path, seconds=3.0, meta={"fatigue": word})
    done = command("p.csv", "--out", "s.csv", cwd=tmp_path, module="fes_gym.simulate")
    assert done.returncode == 0, done.stderr
    written = read_protocol(tmp_path / "s.csv").metadata["fatigue"]
    assert written.startswith("on") == on


def test_fatigue_metadata_that_is_not_yes_or_no_is_refused(tmp_path):
    protocol(tmp_path, meta={"fatigue": "maybe"})
    one_line_error(command("p.csv", "--out", "s.csv", cwd=tmp_path, module="fes_gym.simulate"),
                   needle="metadata key 'fatigue' = 'maybe': must be on or off")


def test_subject_overriding_the_file_is_said(tmp_path):
    protocol(tmp_path, meta={"subject": "S7L"})
    done = command("p.csv", "--subject", "S6L", "--out", "s.csv", cwd=tmp_path, module="fes_gym.simulate")
    assert done.returncode == 0 and "--subject S6L overrides the file's '# subject: S7L'" in done.stderr
    assert read_protocol(tmp_path / "s.csv").metadata["subject"] == "S6L"


def test_internal_errors_are_one_line_exit_1_and_debug_shows_the_traceback(capsys):
    def broken(argv):
        raise KeyError("deep inside")

    assert run(broken, [], prog="cmd") == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "internal error: KeyError" in err and "--debug" in err
    with pytest.raises(KeyError):
        run(broken, ["--debug"], prog="cmd")


def test_outputs_are_all_or_nothing_and_keep_an_existing_result(tmp_path):
    old = tmp_path / "a.txt"
    old.write_text("the previous result")
    with pytest.raises(RuntimeError):
        with Outputs() as outputs:
            outputs.file(old).write_text("half")
            outputs.file(tmp_path / "b.txt").write_text("new")
            raise RuntimeError("the work failed")
    assert old.read_text() == "the previous result" and sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]
    with Outputs() as outputs:
        outputs.file(old).write_text("replaced whole")
    assert old.read_text() == "replaced whole" and sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]
    with pytest.raises(UsageError, match="already the output of"):
        with Outputs() as outputs:
            outputs.file(tmp_path / "c.txt", "--out")
            outputs.file(tmp_path / "c.txt", "--plot")
    assert not (tmp_path / "c.txt").exists()


def test_a_terminated_command_leaves_no_temporary_file(tmp_path):
    """SIGTERM (``kill``, or a sweep trial whose Ray worker died) discards the outputs as Ctrl-C does: one line,
    exit 143, and not even the hidden temporary file of an output being written."""
    import signal
    import subprocess
    import sys

    script = ("import sys, time; from fes_gym.cli.common import Outputs, run\n"
              "def main(argv):\n"
              "    with Outputs() as outputs:\n"
              "        outputs.file(sys.argv[1]).write_text('half')\n"
              "        print('writing', flush=True); time.sleep(60)\n"
              "    return 0\n"
              "sys.exit(run(main, [], prog='cmd'))\n")
    proc = subprocess.Popen([sys.executable, "-c", script, str(tmp_path / "out.csv")], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline() == "writing\n"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 143 and err == "cmd: error: terminated (SIGTERM); nothing written\n"
    assert list(tmp_path.iterdir()) == []


def test_diagnose_names_a_sampling_it_cannot_use(tmp_path):
    t = np.arange(31) / 3
    write_protocol(tmp_path / "r.csv", t, np.where(t > 1, 300.0, 0.0), knee_angle_deg=np.full(t.size, 90.0))
    one_line_error(command("r.csv", "--out", "d", cwd=tmp_path, module="fes_gym.diagnose"),
                   needle="r.csv: sampled every 0.333333 s; the diagnosis needs at least 20 Hz")
    assert not (tmp_path / "d").exists()


@pytest.mark.parametrize("argv, where", [
    (["--out", "blocker", "--scenarios", "track_S6L", "--policies", "PID", "--no-bench"], "evaluate.py"),
    (["recordings", "--out", "blocker"], "fes_gym.realdata"),
])
def test_report_folders_that_are_files_are_refused_before_work(tmp_path, argv, where):
    (tmp_path / "blocker").write_text("a file the user keeps")
    (tmp_path / "recordings").mkdir()
    module, script = (None, where) if where.endswith(".py") else (where, None)
    one_line_error(command(*argv, cwd=tmp_path, module=module, script=script), needle="--out blocker")
    assert (tmp_path / "blocker").read_text() == "a file the user keeps"


def test_a_full_disk_names_the_output_not_its_temporary_file(tmp_path):
    import errno

    with pytest.raises(UsageError, match=r"--out .*r\.csv: cannot write \(No space left on device\)"):
        with Outputs() as outputs:
            tmp = outputs.file(tmp_path / "r.csv", "--out")
            raise OSError(errno.ENOSPC, "No space left on device", str(tmp))
    assert not any(tmp_path.iterdir())


def test_a_folder_filled_by_a_writer_is_adopted_whole_or_not_at_all(tmp_path):
    out = tmp_path / "report"
    for fail in (True, False):
        with pytest.raises(RuntimeError) if fail else contextlib.nullcontext():
            with Outputs() as outputs:
                outputs.folder(out, "--out", parents=True)
                scratch = tmp_path / "scratch"
                (scratch / "figures").mkdir(parents=True, exist_ok=True)
                (scratch / "figures" / "a.png").write_bytes(b"png")
                (scratch / "b.json").write_text("{}")
                outputs.adopt(scratch, out)
                if fail:
                    raise RuntimeError("the last writer failed")
        assert out.exists() != fail
    assert (out / "figures" / "a.png").read_bytes() == b"png" and (out / "b.json").read_text() == "{}"


def test_an_output_folder_made_meanwhile_by_another_process_is_used_and_kept(tmp_path, monkeypatch):
    """Two sweep trials sharing --out-dir both find it missing; the second mkdir must not fail (it did: a trial
    died with FileExistsError under load), and a failure of this run must not remove the other's folder."""
    from fes_gym.cli import common as cli

    target = tmp_path / "models"
    check = cli._check_writable_dir
    monkeypatch.setattr(cli, "_check_writable_dir", lambda folder, what, path: (check(folder, what, path),
                                                                                target.mkdir(exist_ok=True)))
    outputs = cli.Outputs()
    assert outputs.folder(target) == target and target.is_dir() and target not in outputs.made_dirs
