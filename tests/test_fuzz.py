"""Property-based fuzzing of every command: malformed protocols, recordings, leg files and argument lists.

Whatever the input, a command exits 0 or 2 (never a traceback, never exit 1 from bad input), says a failure
on one line of stderr, leaves no output behind when it fails and never touches its inputs. The CI profile
runs a few examples per command (the suite stays within its 10 minutes); ``make fuzz`` runs the ``fuzz``
profile (HYPOTHESIS_PROFILE=fuzz), many more.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from clitools import ROOT, command
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from fes_gym.io import read_protocol

settings.register_profile("ci", max_examples=12, deadline=None, derandomize=True,
                          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
settings.register_profile("fuzz", max_examples=300, deadline=None,
                          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

S6L_TOML = (ROOT / "fes_gym" / "subjects" / "S6L.toml").read_text(encoding="utf-8")
WEIRD_NUMBERS = ["nan", "inf", "-inf", "-1", "0", "1e-9", "1e20", "1e308", "420.0001", "1000.5", "-0", "0x10",
                 "", " ", "abc", "1,5", "3e", "1e12", "99990.01"]
NUMBER = st.one_of(st.sampled_from(WEIRD_NUMBERS), st.floats(allow_nan=True, allow_infinity=True).map(repr),
                   st.integers(-10**6, 10**6).map(str), st.floats(0, 500).map(lambda v: f"{v:.2f}"))
TEXT = st.text(st.characters(blacklist_categories=("Cs",)), max_size=12)
META_KEYS = ["subject", "frequency_hz", "fcm", "fatigue", "notes", "pw", "angle_gaps_s", "strange"]
META_VALUES = st.one_of(st.sampled_from(["S6L", "S7L", "S99", "../x", "first", "updated", "yes", "no", "maybe",
                                         "on", "33.3", "5", "150", "[[1, 2]]", "recorded"]), NUMBER, TEXT)
HEADERS = ["time_s,pw_quadriceps_us,pw_hamstrings_us,knee_angle_deg", "time_s,pw_quadriceps_us",
           "time_s,pw_quadriceps_us,knee_angle_deg", "time_s,knee_angle_deg", "pw_quadriceps_us,time_s",
           "time_s,pw_quadriceps_us,time_s", "time_s,pw_quadriceps_us,extra", ""]


@st.composite
def csv_files(draw) -> bytes:
    """A SPEC 5 file, mostly well formed, with something wrong (or odd) in it."""
    if draw(st.integers(0, 9)) == 0:
        return draw(st.binary(max_size=200))
    lines = [f"# {draw(st.sampled_from(META_KEYS))}: {draw(META_VALUES)}" for _ in range(draw(st.integers(0, 3)))]
    header = draw(st.sampled_from(HEADERS))
    lines.append(header)
    n_cols = len(header.split(",")) if header else 2
    dt = draw(st.sampled_from([0.01, 0.001, 1 / 3, 0.05, 1.0, 0.0]))
    t0 = draw(st.sampled_from([0.0, 99990.0, -1.0, 1e12]))
    good_row = st.tuples(st.floats(0, 420).map(lambda v: f"{v:.1f}"), st.floats(30, 100).map(lambda v: f"{v:.2f}"))
    for k in range(draw(st.integers(0, 40))):
        pw, angle = draw(good_row)
        cells = [f"{t0 + k * dt:.12g}", pw, pw if n_cols > 3 else angle, angle][:n_cols]
        if draw(st.integers(0, 6)) == 0:
            cells[draw(st.integers(0, n_cols - 1))] = draw(NUMBER)
        if draw(st.integers(0, 15)) == 0:
            cells = cells[:-1]
        lines.append(",".join(cells))
    text = "\n".join(lines) + draw(st.sampled_from(["\n", "", "\r\n"]))
    return (b"\xef\xbb\xbf" if draw(st.booleans()) else b"") + text.encode("utf-8", "surrogatepass")


@st.composite
def leg_files(draw) -> bytes:
    """The S6L leg file with one value replaced, a line dropped or garbage added."""
    lines = S6L_TOML.splitlines()
    kind = draw(st.integers(0, 3))
    k = draw(st.integers(0, len(lines) - 1))
    if kind == 0 and "=" in lines[k]:
        key = lines[k].split("=")[0].strip()
        value = draw(st.one_of(NUMBER, st.sampled_from(['"a/b"', '"..."', '""', "[1, 2]", "true", '"x"', "1e-9"])))
        lines[k] = f"{key} = {value}"
    elif kind == 1:
        del lines[k]
    elif kind == 2:
        lines.insert(k, draw(TEXT))
    return (b"\xef\xbb\xbf" if draw(st.booleans()) else b"") + "\n".join(lines).encode("utf-8", "surrogatepass")


PROGRESS_PREFIXES = ("[realdata ", "identify: ", "diagnose: ")  # the commands' progress lines on stderr


def _check(done, folder: Path, inputs: dict[str, bytes]) -> None:
    """Exit 0 or 2; on failure one line and nothing new in the folder (at any depth); inputs untouched either way."""
    event(f"exit {done.returncode}")  # the balance of accepted and refused draws (--hypothesis-show-statistics)
    assert done.returncode in (0, 2), (done.returncode, done.stderr)
    assert "Traceback" not in done.stderr, done.stderr
    for name, data in inputs.items():
        assert (folder / name).read_bytes() == data, f"{name} was modified"
    if done.returncode:  # progress lines (a long command says what it does) may come before the one line
        said = [line for line in done.stderr.strip().splitlines() if not line.startswith(PROGRESS_PREFIXES)]
        assert len(said) == 1, done.stderr
        expected = {q for name in inputs for q in [Path(name), *Path(name).parents] if q != Path(".")}
        assert {q.relative_to(folder) for q in folder.rglob("*")} == expected, "a failed command left an output"


def _reads_back(done, csv: Path) -> None:
    """What a command accepted is a SPEC 5 file again: no 'nan', nothing outside the ranges its reader checks."""
    if done.returncode == 0:
        read_protocol(csv, recording=True)


def _folder(tmp_path_factory, files: dict[str, bytes]) -> Path:
    folder = tmp_path_factory.mktemp("fuzz")
    for name, data in files.items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_bytes(data)
    return folder


@given(data=csv_files(), leg=leg_files(), use_leg=st.booleans(),
       extra=st.lists(st.sampled_from(["--fatigue", "--no-fatigue", "--method=reference", "--fcm=updated",
                                       "--fcm=1e9", "--fcm=nan", "--subject=S7L", "--plot=s.png", "--plot=s.txt",
                                       "--out=p.csv", "--out=.", "--out=missing/s.csv"]), max_size=3))
def test_simulate_fuzz(tmp_path_factory, data, leg, use_leg, extra):
    inputs = {"p.csv": data, "leg.toml": leg}
    folder = _folder(tmp_path_factory, inputs)
    argv = ["p.csv", "--out", "s.csv", *(["--subject", "leg.toml"] if use_leg else []), *extra]
    done = command(*argv, cwd=folder, module="fes_gym.simulate")
    _check(done, folder, inputs)
    _reads_back(done, folder / next((a.removeprefix("--out=") for a in reversed(extra) if a.startswith("--out=")),
                                    "s.csv"))


@given(data=csv_files(), extra=st.lists(st.sampled_from(["--fcm=updated", "--fcm=-3", "--subject=S99",
                                                         "--out=r.csv", "--out=p.csv", "--subject=S9R"]), max_size=2))
def test_diagnose_fuzz(tmp_path_factory, data, extra):
    inputs = {"r.csv": data}
    folder = _folder(tmp_path_factory, inputs)
    _check(command("r.csv", "--out", "d", *extra, cwd=folder, module="fes_gym.diagnose"), folder, inputs)


@given(data=csv_files(), leg=leg_files(),
       extra=st.lists(st.sampled_from(["--template=leg.toml", "--template=S99", "--name=a/b", "--name=..",
                                       "--report=r.csv", "--report=leg.toml", "--out=r.csv", "--out=x.txt"]),
                      max_size=2))
def test_identify_fuzz(tmp_path_factory, data, leg, extra):
    inputs = {"r.csv": data, "leg.toml": leg}
    folder = _folder(tmp_path_factory, inputs)
    _check(command("r.csv", "--out", "fit.toml", *extra, cwd=folder, module="fes_gym.identify"), folder, inputs)


@given(leg=leg_files(), argv=st.lists(st.one_of(
    st.tuples(st.sampled_from(["--duration", "--seed", "--coloured-noise", "--quantum"]), NUMBER),
    st.tuples(st.just("--leg"), st.sampled_from(["leg.toml", "S99", "S7L", ""])),
    st.tuples(st.just("--effect"), st.sampled_from(["fatigue", "nope", "fatigue:nope", "sensor_offset", ":"])),
    st.tuples(st.just("--filter"), st.sampled_from(["causal", "x"]))), max_size=3))
def test_generator_fuzz(tmp_path_factory, leg, argv):
    inputs = {"leg.toml": leg}
    folder = _folder(tmp_path_factory, inputs)
    flat = [w for pair in argv for w in pair]
    if "--duration" not in flat:
        flat += ["--duration", "4"]  # a valid draw generates a short recording, seconds
    _check(command("g.csv", "t.json", *flat, cwd=folder, module="fes_gym.diagnose.generator"), folder, inputs)


@given(argv=st.lists(st.one_of(
    st.tuples(st.sampled_from(["--fcm", "--weighting"]), NUMBER),
    st.tuples(st.just("--strategy"), st.sampled_from(["0", "4", "x", ""])),
    st.tuples(st.just("--subject"), st.sampled_from(["S99", "../S6L"])),
    st.tuples(st.just("--out"), st.sampled_from([".", "missing/p.csv", "leg.toml"]))), min_size=1, max_size=3))
def test_synthesize_fuzz(tmp_path_factory, argv):
    inputs = {"leg.toml": S6L_TOML.encode()}
    folder = _folder(tmp_path_factory, inputs)
    flat = [w for pair in argv for w in pair]
    _check(command("--strategy", "1", "--subject", "leg.toml", "--out", "p.csv", *flat, cwd=folder,
                   module="fes_gym.synthesize"), folder, inputs)


HYPER_KEYS = ["batch_size", "learning_rate", "gamma", "tau", "ent_coef", "target_entropy", "buffer_size",
              "learning_starts", "train_freq", "gradient_steps", "nope"]


@pytest.mark.slow
@given(argv=st.lists(st.one_of(
    st.tuples(st.sampled_from(["--timesteps", "--seed", "--n-envs", "--max-minutes", "--eval-freq", "--w-co",
                               "--ent-coef", "--target-entropy", "--threads", "--fcm"]), NUMBER),
    st.tuples(st.just("--hyperparams"), st.builds(lambda k, v: f"{k}:{v}", st.sampled_from(HYPER_KEYS), NUMBER)),
    st.tuples(st.just("--env-wrapper"),
              st.sampled_from(["os.path", "fes_gym.cli.common.Outputs", "x", "agents.nope.A"])),
    st.tuples(st.just("--init-from"), st.sampled_from(["junk.zip", "missing.zip"])),
    st.tuples(st.just("--name"), st.sampled_from(["a/b", "..", "ok"]))), min_size=1, max_size=3))
@settings(max_examples=6)
def test_train_fuzz(tmp_path_factory, argv):
    inputs = {"junk.zip": b"PK\x03\x04 not a model"}
    folder = _folder(tmp_path_factory, inputs)
    flat = [w for pair in argv for w in pair]
    done = command("--algo", "sac", "--out-dir", "m", "--tb-dir", "tb", *flat, "--timesteps", "1", cwd=folder,
                   script="train.py")
    if done.returncode == 0:  # a valid draw trained one step: its files are outputs, not leftovers
        return
    _check(done, folder, inputs)


@given(data=st.binary(max_size=300), out=st.sampled_from(["e.csv", "log.mat", ".", "missing/e.csv"]),
       freq=NUMBER)
def test_ema_fuzz(tmp_path_factory, data, out, freq):
    inputs = {"log.mat": data}
    folder = _folder(tmp_path_factory, inputs)
    _check(command("log.mat", "--out", out, "--frequency-hz", freq, cwd=folder, module="fes_gym.datasets.ema"),
           folder, inputs)


EMA_NAMES = ["2019-07-02_093734_rc-quadriceps.mat", "2019-07-02_094000_openloop.mat", "2019-07-02_094500_pid.mat",
             "x.mat"]
ODD_VALUES = [float("nan"), float("inf"), -1.0, 0.0, 1e9, 500.0, 1000.5, -90.0, 151.0, 1e300]


@st.composite
def ema_logs(draw) -> bytes:
    """A lab log (``fes_gym.datasets.ema``'s layout) of under a second, mostly well formed, with something wrong
    (or odd) in it: a value, a missing table or row, tables the other way round, times that go back; or garbage."""
    import io

    import numpy as np
    import scipy.io

    if draw(st.integers(0, 7)) == 0:
        return draw(st.binary(max_size=200))
    n = draw(st.integers(0, 40))
    t = 0.8 + draw(st.sampled_from([0.005, 0.01, 0.0, -0.01, 1.0])) * np.arange(n)
    pitch = 90.0 - np.array(draw(st.lists(st.floats(0, 60), min_size=n, max_size=n)))
    tables = {"angle_err_lists": np.vstack([np.r_[0.0, pitch], np.zeros(n + 1), np.r_[0.0, t]]),
              "stim_lists": np.vstack([np.full(n, draw(st.sampled_from([0.0, 32.0]))), np.zeros(n),
                                       np.full(n, draw(st.sampled_from([0.0, 300.0, 500.0]))), np.zeros(n), t])}
    for _ in range(draw(st.integers(0, 2))):
        name = draw(st.sampled_from(sorted(tables)))
        a = tables[name]
        kind = draw(st.integers(0, 3))
        if kind == 0 and a.size:
            a.flat[draw(st.integers(0, a.size - 1))] = draw(st.sampled_from(ODD_VALUES))
        elif kind == 1:
            tables[name] = a[:-1]
        elif kind == 2:
            tables[name] = a.T.copy()
        else:
            del tables[name]
            if not tables:
                break
    buf = io.BytesIO()
    scipy.io.savemat(buf, tables)
    return buf.getvalue()


@given(logs=st.lists(st.tuples(st.sampled_from(EMA_NAMES), ema_logs()), max_size=3, unique_by=lambda x: x[0]),
       argv=st.lists(st.one_of(st.tuples(st.just("--frequency-hz"), NUMBER),
                               st.tuples(st.just("--template"), st.sampled_from(["S7L", "S99", "leg.toml", "../x"])),
                               st.tuples(st.just("--out"), st.sampled_from([".", "missing/r", "logs", "r"]))),
                     max_size=2))
def test_realdata_fuzz(tmp_path_factory, logs, argv):
    # a session folder holds other files too (and may hold no log at all)
    inputs = {f"logs/{name}": data for name, data in logs} | {"logs/notes.txt": b"trial 2 aborted", "leg.toml":
                                                                S6L_TOML.encode()}
    folder = _folder(tmp_path_factory, inputs)
    flat = [w for pair in argv for w in pair]
    _check(command("logs", "--out", "r", *flat, cwd=folder, module="fes_gym.realdata"), folder, inputs)


@given(pattern=csv_files(), model=st.one_of(st.binary(max_size=100), st.just(b"PK\x03\x04 not a model")),
       argv=st.lists(st.one_of(
           st.tuples(st.just("--policies"), st.sampled_from(["oracle", "PPO", "SAC", "nope", "MPC"])),
           st.tuples(st.just("--scenarios"), st.sampled_from(["nope", "unseen_track_S10R", ""])),
           st.tuples(st.just("--out"), st.sampled_from([".", "missing/e", "pat", "pat/p.csv"])),
           st.tuples(st.sampled_from(["--models", "--patterns"]), st.sampled_from(["none", "leg.toml", "pat"]))),
           max_size=2))
def test_evaluate_fuzz(tmp_path_factory, pattern, model, argv):
    # the policies that replay files: a malformed oracle pattern and a garbage model where the comparison looks
    # for them (what it reports unavailable, with the reason, or refuses); no training, no synthesis
    header = b"# subject: S6L\n# strategy: strategy1\n"
    inputs = {"pat/p.csv": header + pattern, "m/ppo_track_S6L.zip": model, "leg.toml": S6L_TOML.encode()}
    folder = _folder(tmp_path_factory, inputs)
    flat = [w for pair in argv for w in pair]
    _check(command("--scenarios", "track_S6L", "--policies", "oracle", "PPO", "--patterns", "pat", "--models", "m",
                   "--no-bench", "--no-synthesize", "--out", "e", *flat, cwd=folder, script="evaluate.py"),
           folder, inputs)
