"""Never destroy a user's data, never a traceback: the regressions of the hardening review, each run as an
outside check does: from another folder, the modules' own ``__main__`` (a subprocess with PYTHONPATH set where
it matters: overwritten inputs, unwritable folders, a committed model)."""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import stat
from pathlib import Path

import numpy as np
import pytest
from clitools import ROOT, command, one_line_error

from fes_gym.cli.common import Outputs, UsageError, run
from fes_gym.io import read_protocol, write_protocol
from fes_gym.model import FatigueParams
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
@pytest.mark.slow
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
@pytest.mark.slow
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


@pytest.mark.slow
def test_train_never_replaces_a_named_model_unless_told(tmp_path):
    (tmp_path / "m").mkdir()
    (tmp_path / "m" / "x.zip").write_bytes(b"the committed model")
    done = command("--algo", "ppo", "--timesteps", "1024", "--out-dir", "m", "--name", "x", "--tb-dir", "tb",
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
    one_line_error(done, needle="must be in [10, 5000] N (a human quadriceps)")
    assert not (tmp_path / "s.csv").exists()


@pytest.mark.parametrize("edit, needle", [
    (lambda s: s.replace('name = "S6L"', 'name = "../evil"'), "key 'name' = '../evil'"),
    (lambda s: s.replace("mass_kg = 50.0", "mass_kg = 1e-9"), "key 'mass_kg' = 1e-09: must be in [10, 300] kg"),
    # values far beyond any knee's (a typo, another unit): refused, never simulated (the file ends in [quadriceps])
    (lambda s: s.replace("height_m = 1.69", "height_m = 1e-300"), "key 'height_m' = 1e-300: must be in [0.5, 2.5] m"),
    (lambda s: s + "moment_arm_m = 1e308\n", "key 'quadriceps.moment_arm_m' = 1e+308: must be in (0, 0.2] m"),
    (lambda s: s + "tau_c_s = 1e-300\n", "key 'quadriceps.tau_c_s' = 1e-300: must be in [0.0001, 1] s"),
    (lambda s: s + "b = 1e-300\n", "key 'quadriceps.b' = 1e-300: must be in [0.01, 10]"),
    (lambda s: s + "current_ma = 1e9\n", "key 'quadriceps.current_ma' = 1000000000.0: must be in [1, 150] mA"),
    (lambda s: s + "[hamstrings]\nks_n_per_m = 1e308\n", "'hamstrings.ks_n_per_m' = 1e+308: must be in (0, 1e+07] N/m"),
    (lambda s: s + "[joint]\nviscosity_nms = 1e308\n", "'joint.viscosity_nms' = 1e+308: must be in [0, 1000] N m"),
])
def test_bad_leg_files_are_refused_at_load(tmp_path, edit, needle):
    leg = tmp_path / "leg.toml"
    leg.write_text(edit(S6L_TOML), encoding="utf-8")
    with pytest.raises(SubjectError, match=re.escape(needle)):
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


# -- issue 34: special files, symlink loops, folder typos, a pipe, a file's bad lines, the Gymnasium API ----------

def _specials(folder: Path, suffix: str) -> dict[str, Path]:
    """Outputs that are no regular file: a FIFO, a symlink loop and a name inside it."""
    found = {"fifo": folder / f"fifo{suffix}", "loop": folder / f"loop{suffix}",
             "inside_loop": folder / f"loop{suffix}" / f"x{suffix}"}
    os.mkfifo(found["fifo"])
    found["loop"].symlink_to(found["loop"].name)
    return found


def _kinds(folder: Path) -> dict[str, int]:
    """Each entry's name and file type: what a regular file renamed over a special one would change."""
    return {p.name: stat.S_IFMT(os.lstat(p).st_mode) for p in folder.iterdir()}


@pytest.mark.parametrize("option, suffix", [("--out", ".csv"), ("--plot", ".png")])
def test_an_output_that_is_a_fifo_or_a_symlink_loop_is_refused_untouched(tmp_path, option, suffix):
    protocol(tmp_path)
    specials = _specials(tmp_path, suffix)
    before = _kinds(tmp_path)
    for kind, path in specials.items():
        target = str(path.relative_to(tmp_path))
        argv = ["--out", target] if option == "--out" else ["--out", "s.csv", "--plot", target]
        done = command("p.csv", "--subject", "S6L", *argv, cwd=tmp_path, module="fes_gym.simulate")
        one_line_error(done, needle=f"{option} {target}: " + ("leads through a symlink loop" if "loop" in kind else
                                                              "is a FIFO, not a regular file; refusing to replace it"))
    assert _kinds(tmp_path) == before  # no s.csv, no temporary file; the FIFO and the link as they were


@pytest.mark.skipif(os.geteuid() != 0, reason="making a device node needs root")
def test_as_root_a_device_such_as_dev_null_is_refused_never_replaced(tmp_path):
    null = tmp_path / "null"  # a copy of /dev/null's node: the real one must not be at stake if this fails
    os.mknod(null, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    protocol(tmp_path)
    done = command("p.csv", "--subject", "S6L", "--out", "null", cwd=tmp_path, module="fes_gym.simulate")
    one_line_error(done, needle="--out null: is a character device, not a regular file; refusing to replace it")
    assert stat.S_ISCHR(os.lstat(null).st_mode) and os.lstat(null).st_rdev == os.makedev(1, 3)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["null", "p.csv"]


def test_a_special_file_put_in_place_while_the_command_ran_is_not_replaced(tmp_path):
    out = tmp_path / "o.csv"
    with pytest.raises(UsageError, match="o.csv: is a FIFO"):
        with Outputs() as outputs:
            outputs.file(out).write_text("result")
            os.mkfifo(out)
    assert stat.S_ISFIFO(os.lstat(out).st_mode) and [p.name for p in tmp_path.iterdir()] == ["o.csv"]


def test_the_python_api_writer_refuses_a_special_file_too(tmp_path):
    specials = _specials(tmp_path, ".csv")
    before = _kinds(tmp_path)
    for kind, path in specials.items():
        with pytest.raises(ValueError, match="leads through a symlink loop" if "loop" in kind else
                           "is a FIFO, not a regular file; refusing to replace it"):
            write_protocol(path, [0.0, 0.01], [0.0, 0.0])
    assert _kinds(tmp_path) == before


def test_an_output_folder_that_is_a_fifo_or_a_symlink_loop_is_refused(tmp_path):
    protocol(tmp_path, "r.csv", seconds=4.0, angle=True)
    specials = _specials(tmp_path, "")
    before = _kinds(tmp_path)
    for kind, path in specials.items():
        with pytest.raises(UsageError, match="leads through a symlink loop" if "loop" in kind else
                           "is a FIFO, not a folder"):
            Outputs().folder(path)
        target = str(path.relative_to(tmp_path))
        one_line_error(command("r.csv", "--out", target, cwd=tmp_path, module="fes_gym.diagnose"), needle=target)
    assert _kinds(tmp_path) == before


@pytest.mark.parametrize("module, argv", [("fes_gym.simulate", ["--subject", "S6L", "--out", "x.csv"]),
                                          ("fes_gym.datasets.ema", ["--out", "x.csv"]),
                                          ("fes_gym.diagnose", ["--out", "d"])])
def test_an_input_through_a_symlink_loop_is_one_line_and_exit_2(tmp_path, module, argv):
    (tmp_path / "loop").symlink_to("loop")
    one_line_error(command("loop", *argv, cwd=tmp_path, module=module), needle="loop: leads through a symlink loop")
    assert [p.name for p in tmp_path.iterdir()] == ["loop"]


@pytest.mark.parametrize("module, argv", [("fes_gym.simulate", ["--subject", "S6L", "--out", "x.csv"]),
                                          ("fes_gym.diagnose", ["--out", "d"])])
def test_an_input_that_is_a_device_is_refused_before_reading(tmp_path, module, argv):
    # /dev/null stands for /dev/zero, which a reader that tried would read until the memory ran out
    one_line_error(command("/dev/null", *argv, cwd=tmp_path, module=module),
                   needle="/dev/null: is a device, not a file")
    assert list(tmp_path.iterdir()) == []


def test_an_ema_log_that_is_a_fifo_is_refused_without_opening_it(tmp_path):
    os.mkfifo(tmp_path / "log.mat")  # opened, it would block: only its type is looked at
    one_line_error(command("log.mat", "--out", "x.csv", cwd=tmp_path, module="fes_gym.datasets.ema"),
                   needle="log.mat: not a regular file")


@pytest.mark.parametrize("argv, needle", [
    (["--models", "none"], "--models none: no such folder"),
    (["--models", "p.csv", "--policies", "SAC"], "--models p.csv: not a folder"),
    (["--models", "loop", "--policies", "PPO-int"], "--models loop: leads through a symlink loop"),
    (["--patterns", "none", "--policies", "oracle"], "--patterns none: no such folder"),
])
def test_a_typo_in_an_input_folder_is_an_error_never_an_empty_report(tmp_path, argv, needle):
    protocol(tmp_path)
    (tmp_path / "loop").symlink_to("loop")
    done = command(*argv, "--scenarios", "track_S6L", "--no-bench", "--out", "e", cwd=tmp_path, script="evaluate.py")
    one_line_error(done, needle=needle)
    assert not (tmp_path / "e").exists()


def test_the_evaluation_api_and_the_model_cards_refuse_a_missing_folder_too(tmp_path):
    from lab.agents.evaluation import Sources

    sources = Sources(tmp_path / "models", tmp_path / "patterns")
    with pytest.raises(ValueError, match="models_dir .*models: no such folder"):
        sources.check(["PID", "PPO"])
    with pytest.raises(ValueError, match="patterns_dir .*patterns: no such folder"):
        sources.check(["oracle"])
    sources.check(["PID", "MPC"])  # they read neither folder
    one_line_error(command("--models", "none", cwd=tmp_path, module="lab.agents.model_cards"),
                   needle="--models none: no such folder")


@pytest.mark.slow
def test_simulate_reads_a_pipe_once(tmp_path):
    import subprocess
    import sys

    text = protocol(tmp_path).read_text(encoding="utf-8")
    leg = tmp_path / "leg.toml"
    leg.write_text("pw_max_us = 250.0\n" + S6L_TOML, encoding="utf-8")
    env = dict(os.environ, PYTHONPATH=str(ROOT), NUMBA_NUM_THREADS="1")

    def piped(*argv: str):
        return subprocess.run([sys.executable, "-m", "fes_gym.simulate", "/dev/stdin", *argv], input=text, cwd=tmp_path,
                              env=env, capture_output=True, text=True, timeout=300)

    done = piped("--subject", "S6L", "--out", "s.csv")
    assert done.returncode == 0, done.stderr
    assert read_protocol(tmp_path / "s.csv").knee_angle_deg is not None
    # above this leg's PW_max: refused, the sample named from the one reading of the pipe
    one_line_error(piped("--subject", "leg.toml", "--out", "t.csv"), needle="/dev/stdin:34:2 (pw_quadriceps_us): "
                   "pulse width 300 us exceeds PW_max = 250 us")
    assert not (tmp_path / "t.csv").exists()


@pytest.mark.parametrize("module, out", [("fes_gym.simulate", "s.csv"), ("fes_gym.diagnose", "d")])
@pytest.mark.parametrize("value, needle", [("1e9", "= 1e+09: must be in [10, 5000] N (a human quadriceps)"),
                                           ("lots", "= 'lots': must be 'first', 'updated' or a force in N")])
def test_a_bad_fcm_line_is_named_by_its_file_and_key_not_as_an_option(tmp_path, module, out, value, needle):
    protocol(tmp_path, "r.csv", seconds=4.0, angle=True, meta={"fcm": value})
    err = one_line_error(command("r.csv", "--out", out, cwd=tmp_path, module=module),
                         needle=f"r.csv: metadata key 'fcm' {needle}")
    assert "--fcm" not in err and not (tmp_path / out).exists()


@pytest.mark.parametrize("value, needle", [("0", "= 0: must be in [10, 100] Hz"),
                                           ("1e6", "= 1e+06: must be in [10, 100] Hz"),
                                           ("-50", "= -50: must be in [10, 100] Hz"),
                                           ("fast", "= 'fast': not a number")])
def test_diagnose_refuses_a_recording_frequency_outside_10_to_100_hz(tmp_path, value, needle):
    protocol(tmp_path, "r.csv", seconds=4.0, angle=True, meta={"frequency_hz": value})
    one_line_error(command("r.csv", "--out", "d", cwd=tmp_path, module="fes_gym.diagnose"),
                   needle=f"r.csv: metadata key 'frequency_hz' {needle}")
    assert not (tmp_path / "d").exists()


def test_diagnose_models_a_recording_at_its_own_frequency_and_says_so(tmp_path, capsys):
    from fes_gym.diagnose.__main__ import _parser, _recording

    protocol(tmp_path, "r.csv", seconds=4.0, angle=True, meta={"frequency_hz": "50"})
    leg, _, _ = _recording(_parser().parse_args([str(tmp_path / "r.csv"), "--out", str(tmp_path / "d")]))
    assert leg.frequency_hz == 50.0 and load_subject("S6L").frequency_hz == 20.0
    said = f"diagnose: {tmp_path / 'r.csv'}: stimulated at 50 Hz ('# frequency_hz:'), the leg S6L at 20 Hz: "
    assert said + "modelled at the recording's 50 Hz" in capsys.readouterr().err


@pytest.mark.parametrize("kwargs, needle", [
    ({"fatigue": {"mu_min": math.nan}}, "fatigue mu_min = nan: must be in [0, 1]"),
    ({"fatigue": {"t_fat_s": 0}}, "fatigue t_fat_s = 0: must be in [1, 100000] s"),
    ({"fatigue": FatigueParams(t_rec_s=math.inf)}, "fatigue t_rec_s = inf: must be in [1, 100000] s"),
    ({"fcm": 1e9}, "fcm = 1e+09: must be in [10, 5000] N (a human quadriceps)"),
    ({"w_err": 1e308}, "w_err = 1e+308: must be in [0, 1e+06]"),
    ({"w_co": math.nan}, "w_co = nan: must be in [0, 1e+06]"),
    ({"w_h": -math.inf}, "w_h = -inf: must be in [0, 1e+06]"),
    ({"w_q": "1"}, "w_q = '1': must be a number in [0, 1e+06]"),
    ({"obs_noise_deg": 1e300}, "obs_noise_deg = 1e+300: must be in [0, 90] deg"),
    ({"control_dt": math.inf}, "invalid control_dt inf"),
])
def test_gym_make_refuses_what_the_commands_refuse(kwargs, needle):
    import gymnasium as gym

    from fes_gym import ENV_ID

    with pytest.raises(ValueError, match=re.escape(f"{ENV_ID}: {needle}")):
        gym.make(f"fes_gym:{ENV_ID}", **kwargs)


# -- issue 34, the last mile: physical ranges of a log and a file, a leg through a link loop, a PPO budget, NaN --

def _ema_log(folder: Path, edit=None) -> Path:
    """A lab log of a second (``fes_gym.datasets.ema``'s layout: placeholder row, angle at 200 Hz, stimulation at
    100 Hz with the quadriceps at 32 mA), ``edit(angle, stim)`` applied to its tables before it is saved."""
    import scipy.io

    t = 0.8 + np.arange(200) * 0.005
    angle = np.vstack([np.r_[0.0, 10.0 * t], np.zeros(t.size + 1), np.r_[0.0, t]])
    ts = np.arange(0.0, 1.9, 0.01)
    stim = np.vstack([np.full(ts.size, 32.0), np.zeros(ts.size), np.full(ts.size, 300.0), np.zeros(ts.size), ts])
    if edit:
        edit(angle, stim)
    path = folder / "2019-07-02_093734_rc-quadriceps.mat"
    scipy.io.savemat(path, {"angle_err_lists": angle, "stim_lists": stim})
    return path


def _put(table: str, row: int, sample: int, value: float):
    def edit(angle, stim):
        {"angle": angle, "stim": stim}[table][row, sample] = value
    return edit


@pytest.mark.parametrize("edit, needle", [
    (_put("angle", 0, 40, 400.0), "variable 'angle_err_lists' pitch_deg, sample 41 = 400: must be in [-150, 150] "
                                  "deg (knee angle = 90 - pitch in [-60, 240] deg)"),
    (_put("angle", 0, 40, -1e9), "pitch_deg, sample 41 = -1e+09: must be in [-150, 150] deg"),
    (_put("stim", 0, 12, 151.0), "variable 'stim_lists' current_quadriceps_ma, sample 13 = 151: must be in [0, 150] "
                                 "mA (a surface stimulator's range)"),
    (_put("stim", 1, 3, -2.0), "current_hamstrings_ma, sample 4 = -2: must be in [0, 150] mA"),
    (lambda angle, stim: (_put("angle", 2, 200, 1e300)(angle, stim), _put("stim", 4, 189, 1e300)(angle, stim)),
     "the logs span 1e+300 s"),  # refused before a grid of 1e302 samples is allocated
])
def test_an_ema_log_outside_physical_ranges_is_refused_at_its_first_bad_sample(tmp_path, edit, needle):
    log = _ema_log(tmp_path, edit)
    done = command(log.name, "--out", "r.csv", cwd=tmp_path, module="fes_gym.datasets.ema")
    assert str(log.name) in one_line_error(done, needle=needle)
    assert sorted(p.name for p in tmp_path.iterdir()) == [log.name]


def test_an_ema_log_keeps_reading_a_non_finite_pitch_as_a_gap(tmp_path):
    from fes_gym.datasets import ema

    rec = ema.load(_ema_log(tmp_path, _put("angle", 0, 40, math.nan)))
    assert "1 angle samples with a non-finite value or time dropped" in rec.metadata["notes"]
    assert np.isfinite(rec.knee_angle_deg).all()


@pytest.mark.parametrize("module, argv", [("fes_gym.simulate", ["p.csv", "--out", "s.csv"]),
                                          ("fes_gym.diagnose", ["p.csv", "--out", "d"]),
                                          ("fes_gym.synthesize", ["--strategy", "1", "--out", "s.csv"])])
def test_a_leg_file_through_a_symlink_loop_is_one_line_naming_it(tmp_path, module, argv):
    protocol(tmp_path, seconds=4.0, angle=True)
    (tmp_path / "b.toml").symlink_to("a.toml")
    (tmp_path / "a.toml").symlink_to("b.toml")
    before = _kinds(tmp_path)
    one_line_error(command(*argv, "--subject", "a.toml", cwd=tmp_path, module=module),
                   needle="a.toml: leads through a symlink loop")
    assert _kinds(tmp_path) == before
    (tmp_path / "dir.toml").mkdir()
    with pytest.raises(SubjectError, match="dir.toml: not a regular file"):
        load_subject(tmp_path / "dir.toml")  # a folder named like a leg file: said so


def test_train_refuses_a_ppo_budget_below_one_rollout_before_building_anything(tmp_path, capsys):
    import train

    argv = ["--algo", "ppo", "--out-dir", str(tmp_path / "m"), "--tb-dir", str(tmp_path / "tb")]
    assert train.main([*argv, "--timesteps", "64"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and ("--timesteps 64: fewer than one ppo rollout, n_steps x n_envs = 512 x 2 = 1024 "
                                     "steps") in err
    assert train.main([*argv, "--timesteps", "64", "--n-envs", "1", "--hyperparams", "n_timesteps:64"]) == 2
    assert "512 x 1 = 512" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())
    # a rollout that fits is accepted (and SAC, off-policy, has no rollout)
    fits = train.parse_args([*argv, "--timesteps", "64", "--n-envs", "1", "--hyperparams", "n_steps:64"])
    assert fits.timesteps == 64
    assert train.parse_args(["--algo", "sac", "--timesteps", "1"]).timesteps == 1


@pytest.mark.parametrize("cells, meta, needle", [
    ("0,0,1e308\n0.01,0,90\n", {}, "p.csv:3:3 (knee_angle_deg) = 1e+308: must be in [-60, 240] deg"),
    ("0,0,90\n0.01,0,-61\n", {}, "p.csv:4:3 (knee_angle_deg) = -61: must be in [-60, 240] deg"),
    ("-1e308,0,90\n1e308,0,90\n", {}, "p.csv:3:1 (time_s) = -1e+308: must be in [-1e+12, 1e+12] s"),
    ("0,0,90\n0.01,0,80\n", {"current_quadriceps_ma": "1e9"},
     "metadata key 'current_quadriceps_ma' = 1e+09: must be in [0, 150] mA"),
])
def test_a_recording_outside_physical_ranges_is_refused_at_read(tmp_path, cells, meta, needle):
    head = "".join(f"# {k}: {v}\n" for k, v in {"subject": "S6L", **meta}.items())
    (tmp_path / "p.csv").write_text(f"{head}time_s,pw_quadriceps_us,knee_angle_deg\n{cells}", encoding="utf-8")
    # identify refuses a still angle before it reads a current
    modules = [("fes_gym.simulate", "s.csv")] + [("fes_gym.identify", "fit.toml")] * (not meta)
    for module, out in modules:
        one_line_error(command("p.csv", "--out", out, cwd=tmp_path, module=module), needle=needle)
    assert [p.name for p in tmp_path.iterdir()] == ["p.csv"]


def test_no_csv_holds_a_nan_the_angle_of_a_protocol_is_left_empty(tmp_path):
    t = np.arange(5) / 100
    path = write_protocol(tmp_path / "p.csv", t, np.zeros(5), knee_angle_deg=np.full(5, math.nan))
    assert "nan" not in path.read_text(encoding="utf-8").lower()
    assert path.read_text(encoding="utf-8").splitlines()[1] == "0,0,0,"  # SPEC 5: the angle cell empty
    assert read_protocol(path).knee_angle_deg is None
    for kwargs, needle in [({"knee_angle_deg": np.r_[90.0, math.nan, 90, 90, 90]},
                            "knee_angle_deg: nan at t = 0.01 s is not a finite number (leave every angle empty"),
                           ({"quadriceps_force_n": np.r_[0.0, 0, 0, math.inf, 0]},
                            "quadriceps_force_n: inf at t = 0.03 s is not a finite number"),
                           ({"hamstrings_force_n": np.full(5, math.nan)}, "hamstrings_force_n: nan at t = 0 s"),
                           ({"t_s": np.r_[0.0, math.nan, 0.02, 0.03, 0.04]}, "time_s: sample times must be finite"),
                           ({"t_s": t[::-1]}, "increase strictly")]:
        args = {"t_s": t, **kwargs}
        with pytest.raises(ValueError, match=re.escape(needle)):
            write_protocol(tmp_path / "q.csv", args.pop("t_s"), np.zeros(5), **args)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.csv"]



# -- issue 34, another round: empty values, a file name ending in '/', legs and limits made through the API, actions
# that are no numbers, config and sweep values that did not fit their option -----------------------------------

@pytest.mark.parametrize("module, argv, needle", [
    ("fes_gym.diagnose", ["r.csv", "--out", ""], "argument --out: an empty value"),  # was the current folder
    ("fes_gym.simulate", ["r.csv", "--subject", "", "--out", "s.csv"], "argument --subject: an empty value"),
    ("fes_gym.identify", ["r.csv", "--out", "fit.toml", "--report", ""], "argument --report: an empty value"),
    ("fes_gym.simulate", ["r.csv", "--out", "s.csv/"], "--out s.csv/: ends in '/', a folder, not a file name"),
])
def test_an_empty_value_or_a_folder_name_for_a_file_is_refused(tmp_path, module, argv, needle):
    protocol(tmp_path, "r.csv", seconds=4.0, angle=True)
    one_line_error(command(*argv, cwd=tmp_path, module=module), needle=needle)
    assert [p.name for p in tmp_path.iterdir()] == ["r.csv"]


def test_kneefes_without_a_subcommand_says_so_on_one_line(capsys):
    from fes_gym.cli.main import main

    assert main([]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and err.startswith("kneefes: error: no subcommand; one of: simulate")


@pytest.mark.parametrize("change, needle", [
    ({"frequency_hz": 5.0}, "leg S6L: frequency_hz = 5: must be in [10, 100] Hz (SPEC 1)"),
    ({"frequency_hz": 200.0}, "leg S6L: frequency_hz = 200: must be in [10, 100] Hz"),
    ({"frequency_hz": math.nan}, "leg S6L: frequency_hz = nan: must be in [10, 100] Hz"),
    ({"pw_max_us": math.nan}, "leg S6L: pw_max_us = nan: must be in [0, 1000] us"),  # was no limit at all
])
def test_a_leg_made_through_the_api_keeps_spec_1(change, needle):
    from dataclasses import replace

    with pytest.raises(ValueError, match=re.escape(needle)):
        replace(load_subject("S6L"), **change)  # simulate and the env (200 Hz was accepted) never see such a leg


def test_the_api_takes_numpy_numbers_and_refuses_an_fcm_the_commands_refuse():
    import gymnasium as gym

    assert load_subject("S6L", np.int64(270)).quadriceps.fcm_n == 270.0  # was refused
    env = gym.make("fes_gym:KneeFES-v0", fcm=np.float32(250), control_dt=np.float32(0.05)).unwrapped
    assert env.leg.quadriceps.fcm_n == 250.0 and env.control_dt == 0.05
    with pytest.raises(SubjectError, match=re.escape("fcm = 1e+09: must be in [10, 5000] N (a human quadriceps)")):
        load_subject("S6L", 1e9)  # was a 1e9 N quadriceps


def test_the_readers_and_writer_refuse_a_limit_or_a_file_that_would_not_read_back(tmp_path):
    path = tmp_path / "p.csv"
    path.write_text("time_s,pw_quadriceps_us\n0,0\n0.01,1000\n", encoding="utf-8")
    with pytest.raises(ValueError, match=re.escape("pw_max_us = nan: must be in [0, 1000] us")):
        read_protocol(path, pw_max_us=math.nan)  # NaN compared False: 1000 us was read as within the limit
    t = np.array([0.0, 0.01])
    two = "sample times must be finite, increase strictly and be at least two"  # one sample was written
    for args, kwargs, needle in [(([0.0], [0.0]), {}, two), (([], []), {}, two),
                                 ((t, [0, 0]), {"knee_angle_deg": [90, 1e6]},
                                  "knee_angle_deg at t = 0.01 s = 1e+06: must be in [-60, 240] deg"),
                                 (([0, 1e13], [0, 0]), {}, "time_s[1] = 1e+13: must be in [-1e+12, 1e+12] s")]:
        with pytest.raises(ValueError, match=re.escape(needle)):
            write_protocol(tmp_path / "q.csv", *args, **kwargs)
    assert [p.name for p in tmp_path.iterdir()] == ["p.csv"]
    from fes_gym.datasets import ema

    with pytest.raises(ValueError, match=re.escape("stimulation frequency_hz = '50': must be a number in [10, 100]")):
        ema.load(_ema_log(tmp_path), "50")  # was a TypeError


def test_actions_and_seeds_that_are_no_numbers_are_one_line_value_errors():
    import gymnasium as gym

    env = gym.make("fes_gym:KneeFES-v0").unwrapped
    env.reset(seed=0)
    for action in ("ab", {"a": 1}, [1 + 2j, 0]):
        with pytest.raises(ValueError, match=re.escape("action must have 2 value(s) (both), got ")):
            env.step(action)
    vec = gym.make_vec("fes_gym:KneeFES-v0", num_envs=2, vectorization_mode="vector_entry_point")
    vec.reset(seed=np.int64(3))  # was "'numpy.int64' object is not iterable"
    with pytest.raises(ValueError, match=re.escape("seed must be an integer or a list of 2, got 1.5")):
        vec.reset(seed=1.5)
    with pytest.raises(ValueError, match=re.escape("actions must have shape (2, 2) (num_envs, actions), got shape")):
        vec.step(np.zeros(3))
    for kwargs, needle in [({"fcm_margin": "0.1"}, "randomize fcm_margin = '0.1': must be a number in [0, 1]"),
                           ({"fcm_margin": None}, "randomize fcm_margin = None: must be a number"),
                           ({"subjects": "S6L"}, "randomize subjects must be a list of legs, got 'S6L'")]:
        with pytest.raises(ValueError, match=re.escape(needle)):
            gym.make("fes_gym:KneeFES-v0", randomize=kwargs)


@pytest.mark.parametrize("line, needle", [
    ("timesteps: false", "option 'timesteps' = False: needs a value, not true or false"),  # was the default budget
    ("fatigue: 'yes'", "option 'fatigue' = 'yes': true or false (a flag)"),
    ("timesteps: [1, 2]", "option 'timesteps' = [1, 2]: one value, not a list"),
])
def test_a_config_value_that_does_not_fit_its_option_is_named(tmp_path, capsys, line, needle):
    import train

    (tmp_path / "c.yml").write_text(f"algo: sac\n{line}\n", encoding="utf-8")
    with pytest.raises(SystemExit) as stop:
        train.parse_args(["--config", str(tmp_path / "c.yml"), "--out-dir", str(tmp_path / "m")])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and err.count("\n") == 1 and needle in err and "c.yml" in err
    assert [p.name for p in tmp_path.iterdir()] == ["c.yml"]


@pytest.mark.parametrize("seeds, argv, needle", [
    ("[0]", ["--cpus-per-trial", "inf"], "--cpus-per-trial: must be a finite number > 0, got 'inf'"),  # was exit 1
    ("[0, 0]", [], "trial sac_track_seed0: listed twice"),  # two trials wrote one model
    ("[0]", ["--out", "blocker"], "--out"),  # was "[Errno 17] File exists"
])
def test_sweep_values_that_cannot_run_are_refused_before_ray(tmp_path, seeds, argv, needle):
    (tmp_path / "s.yml").write_text(f"seeds: {seeds}\nalgorithms: [sac]\ntasks: [track]\ntrain: {{timesteps: 1}}\n",
                                    encoding="utf-8")
    (tmp_path / "blocker").write_text("a file the user keeps")
    before = snapshot(tmp_path)
    one_line_error(command("s.yml", "--out", "o", *argv, cwd=tmp_path, script="sweep.py"), needle=needle)
    assert snapshot(tmp_path) == before and not (tmp_path / "o").exists()


def test_a_sweep_train_value_that_does_not_fit_and_a_bad_trials_file_are_one_line(tmp_path):
    """A sweep's ``train: {timesteps: false}`` was left out unseen (train.py's default budget ran); evaluate.py
    --sweep on a trials.json that is not one was a TypeError, exit 1; generator --duration 0.02 was scipy's text."""
    sweep_file = tmp_path / "s.yaml"
    sweep_file.write_text("seeds: [0]\nalgorithms: [ppo]\ntasks: [track]\nhyperparameters: {}\n"
                          "train:\n  timesteps: false\n", encoding="utf-8")
    proc = command(str(sweep_file), "--out", str(tmp_path / "out"), cwd=ROOT, script="sweep.py")
    assert one_line_error(proc).strip() == (f"sweep.py: error: {sweep_file}: train: option 'timesteps' = False: "
                                            "needs a value, not true or false")
    assert not (tmp_path / "out").exists()
    (tmp_path / "sweep").mkdir()
    (tmp_path / "sweep" / "trials.json").write_text('{"trials": 3}', encoding="utf-8")
    proc = command("--sweep", str(tmp_path / "sweep"), cwd=ROOT, script="evaluate.py")
    assert "not a sweep's trials.json" in one_line_error(proc)
    proc = command(str(tmp_path / "g.csv"), str(tmp_path / "g.json"), "--duration", "0.02", cwd=tmp_path,
                   module="fes_gym.diagnose.generator")
    assert "--duration" in one_line_error(proc) and not (tmp_path / "g.csv").exists()


def test_a_key_given_twice_in_a_config_or_a_sweep_file_is_one_line(tmp_path):
    """PyYAML keeps the last of two equal keys: ``timesteps: 1000`` then ``timesteps: 600000`` trained the second,
    silently."""
    config = tmp_path / "c.yml"
    config.write_text("algo: ppo\ntimesteps: 1000\ntimesteps: 600000\n", encoding="utf-8")
    proc = command("--config", str(config), "--out-dir", str(tmp_path / "m"), cwd=ROOT, script="train.py")
    assert "key 'timesteps' given twice" in one_line_error(proc) and not (tmp_path / "m").exists()
    sweep_file = tmp_path / "s.yaml"
    sweep_file.write_text("seeds: [0]\nseeds: [1]\nalgorithms: [ppo]\ntasks: [track]\nhyperparameters: {}\n"
                          "train: {}\n", encoding="utf-8")
    proc = command(str(sweep_file), "--out", str(tmp_path / "out"), cwd=ROOT, script="sweep.py")
    assert "key 'seeds' given twice" in one_line_error(proc) and not (tmp_path / "out").exists()


def test_the_synthesis_refuses_a_leg_with_a_recordings_pw_limit():
    """A leg may hold a recording's PW limit (up to 1000 us, for the twin's replay); through the API the synthesis
    took it as its bound and wrote a 1000 us pattern (strategy 1 on a weak S9R)."""
    from dataclasses import replace

    from fes_gym import synthesis
    from fes_gym.errors import InputError
    from fes_gym.synthesis.problem import PatternModel

    leg = replace(load_subject("S9R"), pw_max_us=1000.0).with_fcm(60.0)
    for strategy in ("strategy1", "reduced"):
        with pytest.raises(InputError, match="pw_max_us = 1000 us: a synthesised pattern is delivered"):
            synthesis.STRATEGIES[strategy](leg)
    with pytest.raises(InputError, match="within 420 us"):
        PatternModel(leg, 10, 0.25)  # the MPC's model too
    assert PatternModel(replace(leg, pw_max_us=420.0), 10, 0.25).pw_max_us == 420.0


# -- issue 34, a third round: code in a config, outputs through a link, legs made through the API, logs and
# recordings that cannot be measurements, inputs given twice ----------------------------------------------------

def test_policy_kwargs_are_read_as_data_never_run(tmp_path, capsys):
    """rl-zoo3's policy_kwargs string was eval'ed: --hyperparams, a config or a sweep file could run any code."""
    import train
    from agents.hyperparams import policy_kwargs_of

    argv = ["--algo", "sac", "--timesteps", "1", "--out-dir", str(tmp_path / "m"), "--tb-dir", str(tmp_path / "tb")]
    marker = tmp_path / "ran"
    for value, needle in [(f"__import__('os').system('touch {marker}')", "is not dict(KEY=VALUE, ...)"),
                          ("dict(net_arch=[-5])", "net_arch = [-5]: must be layer sizes")]:  # was torch's, exit 1
        assert train.main([*argv, "--hyperparams", f"policy_kwargs:{value}"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and needle in err, err
    assert not marker.exists() and not any(tmp_path.iterdir())
    assert policy_kwargs_of("dict(net_arch=dict(pi=[64, 64], vf=[64]), log_std_init=-1.0)") == {
        "net_arch": {"pi": [64, 64], "vf": [64]}, "log_std_init": -1.0}


def test_an_output_that_is_a_symlink_is_written_through(tmp_path):
    """The temporary file lay beside the link's target and was renamed over the link itself: across file systems
    (``--out /dev/stdout`` into a file, a link into /dev/shm) the rename failed after the work, with a figure
    already in place; on one, the link became a plain file and its target kept the old result."""
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    target, link = tmp_path / "b" / "sim.csv", tmp_path / "a" / "sim.csv"
    target.write_text("old result", encoding="utf-8")
    link.symlink_to(target)
    with Outputs() as out:
        out.file(link).write_text("new result", encoding="utf-8")
    assert link.is_symlink() and target.read_text(encoding="utf-8") == "new result"
    write_protocol(link, np.array([0.0, 0.01]), np.zeros(2))  # the Python API's writer too
    assert link.is_symlink() and read_protocol(target).t_s.size == 2
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a", "b", "sim.csv", "sim.csv"]


@pytest.mark.parametrize("change, needle", [
    ({"viscosity_nms": math.nan}, "leg S6L: viscosity_nms = nan: must be a finite number"),  # simulated to NaN
    ({"inertia_kgm2": -1.0}, "leg S6L: inertia_kgm2 = -1.0: must be a finite number > 0"),  # a knee at 856 deg
    ({"theta0_rad": 100.0}, "leg S6L: theta0_rad = 100: must be in [0, 3.14159] rad"),  # at rest at 5730 deg
    ({"sensor_offset_deg": math.inf}, "leg S6L: sensor_offset_deg = inf: must be a finite number"),
    ({"quadriceps": {"tau_c_s": 0.0}}, "muscle: tau_c_s = 0.0: must be a finite number > 0"),
    ({"quadriceps": {"fcm_n": -300.0}}, "muscle: fcm_n = -300.0: must be a finite number > 0"),
    ({"hamstrings": {"delay_s": math.nan}}, "muscle: delay_s = nan: must be a finite number >= 0"),  # NaN forces
])
def test_a_leg_made_through_the_api_is_finite_and_physical(change, needle):
    from dataclasses import replace

    leg = load_subject("S6L")
    with pytest.raises(ValueError, match=re.escape(needle)):
        replace(leg, **{k: replace(getattr(leg, k), **v) if isinstance(v, dict) else v for k, v in change.items()})


def _resaved(log: Path, **changes) -> Path:
    import scipy.io

    mat = scipy.io.loadmat(log, squeeze_me=True)
    scipy.io.savemat(log, {k: changes.get(k, lambda a: a)(mat[k]) for k in ("angle_err_lists", "stim_lists")})
    return log


def _shift(table: str, row: int, by: float = 0.0, times: float = 1.0):
    def edit(angle, stim):
        a = {"angle": angle, "stim": stim}[table]
        a[row, 1 if table == "angle" else 0:] = a[row, 1 if table == "angle" else 0:] * times + by
    return edit


@pytest.mark.parametrize("make, needle", [
    (lambda f: _resaved(_ema_log(f), angle_err_lists=lambda a: a + 1j),
     "variable 'angle_err_lists' holds complex numbers"),  # the imaginary part was dropped, a numpy warning said so
    (lambda f: _ema_log(f, _shift("stim", 4, by=100.0)), "starts after the angle log ends (0.805 to 1.795 s): the logs "
                                                         "never overlap"),  # was 'no stimulation delivered', exit 0
    (lambda f: _ema_log(f, lambda a, s: (_shift("angle", 2, times=1e3)(a, s), _shift("stim", 4, times=1e3)(a, s))),
     "angle samples every 5 s (median), more than 0.05 s apart"),  # times in ms: a line per 'gap', exit 0
])
def test_an_ema_log_that_cannot_be_a_measurement_is_refused(tmp_path, make, needle):
    log = make(tmp_path)
    one_line_error(command(log.name, "--out", "r.csv", cwd=tmp_path, module="fes_gym.datasets.ema"), needle=needle)
    assert [p.name for p in tmp_path.iterdir()] == [log.name]


def test_diagnose_refuses_an_angle_that_never_moves(tmp_path):
    """A stuck sensor was diagnosed, exit 0, with every NRMSD 0.00 % (Eq. 19 of a constant angle)."""
    t = np.arange(401) / 100
    write_protocol(tmp_path / "r.csv", t, np.where((t > 1) & (t < 2), 300.0, 0.0), knee_angle_deg=np.full(401, 45.0),
                   metadata={"subject": "S6L"})
    one_line_error(command("r.csv", "--out", "d", cwd=tmp_path, module="fes_gym.diagnose"),
                   needle="r.csv: the knee angle never moves (constant at 45 deg")
    assert [p.name for p in tmp_path.iterdir()] == ["r.csv"]


def test_inputs_given_twice_are_refused(tmp_path):
    """identify fitted a recording given twice (under two names) at double weight; the generator drew and applied
    one effect twice; a protocol's metadata key given twice took the last value."""
    protocol(tmp_path, "r.csv", seconds=4.0, angle=True)
    (tmp_path / "l.csv").symlink_to("r.csv")
    one_line_error(command("r.csv", "l.csv", "--out", "fit.toml", cwd=tmp_path, module="fes_gym.identify"),
                   needle="l.csv: the recording r.csv given twice")
    one_line_error(command("g.csv", "g.json", "--effect", "fatigue", "--effect", "fatigue:linear", "--duration", "3",
                           cwd=tmp_path, module="fes_gym.diagnose.generator"), needle="fatigue given twice")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["l.csv", "r.csv"]
    head = "time_s,pw_quadriceps_us\n0,0\n0.01,100\n"
    (tmp_path / "m.csv").write_text(f"# frequency_hz: 20\n# frequency_hz: 50\n{head}", encoding="utf-8")
    with pytest.raises(ValueError, match=re.escape("m.csv:2:1: metadata key 'frequency_hz' given twice, as '20' and "
                                                   "'50'")):
        read_protocol(tmp_path / "m.csv")
    (tmp_path / "m.csv").write_text(f"# frequency_hz: 20\n# frequency_hz: 20\n{head}", encoding="utf-8")
    assert read_protocol(tmp_path / "m.csv").metadata["frequency_hz"] == "20"  # the same line twice is one


def test_a_step_below_a_nanosecond_and_a_subcommands_errors_name_their_file_and_command(tmp_path, capsys):
    from fes_gym.cli.main import main

    (tmp_path / "p.csv").write_text("time_s,pw_quadriceps_us\n0,0\n1e-300,100\n", encoding="utf-8")
    with pytest.raises(ValueError, match=re.escape("p.csv:3:1 (time_s): step 1e-300 s is below the 1 ns")):
        read_protocol(tmp_path / "p.csv")  # was the grid's words, with no file named
    assert main(["generate", str(tmp_path / "g.csv"), str(tmp_path / "g.csv")]) == 2
    err = capsys.readouterr().err  # was 'python -m fes_gym.diagnose.generator: error: ...'
    assert err.count("\n") == 1 and err.startswith("kneefes generate: error: truth "), err


def test_a_pw_scale_in_ms_a_sweep_that_sets_its_own_folder_and_unreadable_metadata_are_refused(tmp_path, capsys):
    """helper-18's leftovers: pw_scale_us = 0.42 (ms) loaded; a sweep's train: {out-dir: ...} was ignored silently;
    write_protocol wrote a metadata key that its reader splits ('a: b') or a line break, a file that did not read
    back."""
    from dataclasses import replace

    import sweep

    leg = load_subject("S6L")
    with pytest.raises(ValueError, match=re.escape("pw_scale_us = 0.42: must be in [10, 1000] us")):
        replace(leg, pw_scale_us=0.42)
    toml = tmp_path / "leg.toml"
    toml.write_text('name = "X"\nmass_kg = 70.0\nheight_m = 1.7\npw_scale_us = 0.42\n', encoding="utf-8")
    with pytest.raises(ValueError, match=re.escape("(below 10 us: a value in ms?)")):
        load_subject(str(toml))
    spec = tmp_path / "s.yml"
    spec.write_text("algorithms: [ppo]\ntasks: [track]\nseeds: [0]\ntrain:\n  out-dir: elsewhere\n", encoding="utf-8")
    assert sweep.main([str(spec), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "train.out_dir is set by the sweep itself" in err
    assert not (tmp_path / "out").exists()
    for key in ("a: b", "two\nlines", " padded", ""):
        with pytest.raises(ValueError, match="metadata key"):
            write_protocol(tmp_path / "p.csv", np.array([0.0, 0.01]), np.zeros(2), metadata={key: "v"})
    write_protocol(tmp_path / "p.csv", np.array([0.0, 0.01]), np.zeros(2), metadata={"notes": "one\r\ntwo"})
    assert read_protocol(tmp_path / "p.csv").metadata["notes"] == "one two"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["leg.toml", "p.csv", "s.yml"]


# -- issue 34, a fourth round: today's code (policy_kwargs as data, links, metadata keys, the swings and the session
# spread, the MPC's settings) --------------------------------------------------------------------------------------

def test_policy_kwargs_that_nest_deeply_repeat_a_key_or_hold_no_plain_number_are_refused(tmp_path, capsys):
    """A deep chain was the parser's RecursionError / MemoryError, exit 1; a key twice was the last one, silently;
    bytes, sets, complex numbers, dicts and 1e999 (inf) were passed to the policy."""
    import train
    from agents.hyperparams import policy_kwargs_of

    for text in ["dict(a=" + "-" * 3000 + "1)", "dict(a=" + "1+" * 100000 + "1)", "dict(net_arch=[64], net_arch=[8])",
                 "dict(a=b'x')", "dict(a={1, 2})", "dict(a=1j)", "dict(log_std_init=1e999)", "dict(a={'b': 1})",
                 "dict(a=...)"]:
        with pytest.raises(ValueError, match=re.escape("is not dict(KEY=VALUE, ...)")):
            policy_kwargs_of(text)
    assert policy_kwargs_of("dict(net_arch=[8], log_std_init=-1.0, ortho_init=False, x=None)") == {
        "net_arch": [8], "log_std_init": -1.0, "ortho_init": False, "x": None}
    argv = ["--algo", "sac", "--timesteps", "1", "--out-dir", str(tmp_path / "m"), "--tb-dir", str(tmp_path / "tb")]
    assert train.main([*argv, "--hyperparams", "policy_kwargs:dict(a=" + "-" * 3000 + "1)"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("train.py: error: --hyperparams: policy_kwargs: "), err[-300:]
    assert not any(tmp_path.iterdir())


def test_an_output_link_to_another_format_is_refused_before_the_work(tmp_path):
    """--plot fig.png, a link to t.txt: the name's suffix passed and matplotlib refused the target's after the
    work, in words naming no file ("Format 'txt' is not supported")."""
    from fes_gym.cli.common import IMAGE_SUFFIXES

    (tmp_path / "t.txt").write_text("old", encoding="utf-8")
    (tmp_path / "fig.png").symlink_to(tmp_path / "t.txt")
    with pytest.raises(UsageError, match=re.escape("--plot " + str(tmp_path / "fig.png") + " (a link to")):
        Outputs().file(tmp_path / "fig.png", "--plot", IMAGE_SUFFIXES)
    (tmp_path / "ok.png").symlink_to(tmp_path / "target.pdf")  # a link to a figure format is written through
    assert Outputs().file(tmp_path / "ok.png", "--plot", IMAGE_SUFFIXES).suffix == ".pdf"


def test_a_metadata_key_with_any_line_break_the_reader_splits_on_is_refused(tmp_path):
    """The key check looked for '\\r' and '\\n' only: 'a\\u2028b' (or \\x0b, \\x85) was written, and its reader
    (str.splitlines) refused the file it had written."""
    for key in ("a\u2028b", "a\x0bb", "a\x85b", "a\x1cb"):
        with pytest.raises(ValueError, match="metadata key"):
            write_protocol(tmp_path / "p.csv", np.array([0.0, 0.01]), np.zeros(2), metadata={key: "v"})
    assert not any(tmp_path.iterdir())


def test_free_swings_with_nan_negative_or_missing_numbers_are_not_compared():
    """amplitude_trend took a NaN or negative amplitude into a log (LinAlgError, LAPACK's words on stderr) and a
    None damping ratio into a comparison (TypeError); the swing target wrote 'nan %' into the README."""
    from fes_gym.realdata.report import _swings_target
    from fes_gym.swings import amplitude_trend

    def swing(amplitude, model_hz=1.0, model_zeta=0.1):
        return {"trial": "t.csv", "t_start_s": 1.0, "kind": "release", "amplitude_deg": amplitude,
                "measured_hz": 1.0, "measured_damping_ratio": 0.1, "model_hz": model_hz,
                "model_damping_ratio": model_zeta}

    for bad in (swing(math.nan), swing(-1.0), swing(math.inf), swing(1.0, model_zeta=None),
                swing(1.0, model_hz=math.nan)):
        assert amplitude_trend([bad, swing(3.0), swing(10.0)]) is None  # two usable swings: too few
        assert "nan" not in _swings_target([bad, swing(3.0)])["measured"]
    assert amplitude_trend([swing(1.0), swing(3.0), swing(10.0)])["swings"] == 3


def test_a_trials_spread_leaves_out_values_that_are_no_finite_number():
    """A NaN capacity (or a zero or negative one, taken in ln), a None one, or a NaN angle in the opening rest made
    the spread NaN ('nan (ln) | xnan' in the README) or a TypeError."""
    from test_realdata_spread import recording, walked

    from fes_gym.realdata.spread import spread_md, trial_spread

    recs = [recording(6.0), recording(7.0, 1.0), recording(8.0, -1.0), recording(6.0)]
    recs[0].knee_angle_deg[100] = np.nan
    for bad in (math.nan, 0.0, -1.0, None):
        trials = [walked("a", 50, bad), walked("b", 60, 1.1), walked("c", 70, 0.9), walked("d", 80, 1.0)]
        spread = trial_spread(trials, recs)
        assert spread["quantities"]["quadriceps_capacity_factor"]["trials"] == 3
        assert "nan" not in "\n".join(spread_md(spread)).lower()
    assert spread["quantities"]["opening_rest_level_deg"]["trials"] == 4


def test_the_mpcs_settings_and_a_closed_loops_pulses_are_checked():
    """Inverted or NaN force-factor bounds were taken (the estimate NaN or pinned, a negative force), a zero block
    or interval was a ZeroDivisionError, max_batches 0 and a NaN reference planned nothing, silently;
    run_closed_loop let an act give 480 us on a plant whose pw_max_us is 500 (a bare AssertionError otherwise)."""
    from dataclasses import replace

    from fes_gym import criteria
    from fes_gym.model.muscles import with_muscle_model
    from fes_gym.synthesis.mpc import MPCController, run_closed_loop

    leg = with_muscle_model(load_subject("S6L"), "ding")

    def ref(t):
        return criteria.quintic_reference(t, 90.0, 50.0, 2.0)

    for kwargs, needle in [({"fcm_scale_bounds": (5.0, 0.1)}, "lower bound is above"),
                           ({"fcm_scale_bounds": (math.nan, 5.0)}, "fcm_scale_bounds = nan"),
                           ({"fcm_scale_bounds": (-5.0, -1.0)}, "fcm_scale_bounds = -5"),
                           ({"block_s": 0.0}, "block_s = 0"), ({"control_dt_s": 0.0}, "control_dt_s = 0"),
                           ({"horizon_s": 0.05}, "shorter than one block"), ({"max_batches": 0}, "max_batches = 0")]:
        with pytest.raises(ValueError, match=re.escape(needle)):
            MPCController(leg, ref, **kwargs)
    with pytest.raises(ValueError, match="not finite angles"):
        MPCController(leg, lambda t: np.full_like(t, np.nan)).act(0.0, 90.0, 0.0)
    for plant, pw in [(replace(leg, pw_max_us=500.0), 480.0), (leg, math.nan), (leg, -5.0)]:
        with pytest.raises(ValueError, match=re.escape("must be within [0, 420] us")):
            run_closed_loop(plant, lambda *a, pw=pw: (pw, 0.0), ref, 0.2)
    with pytest.raises(ValueError, match=re.escape("control_dt_s = 0")):
        run_closed_loop(leg, lambda *a: (0.0, 0.0), ref, 1.0, control_dt_s=0.0)
