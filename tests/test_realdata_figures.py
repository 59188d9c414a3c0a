"""fes_gym.realdata's figures: one per walked trial, the session's, the free swings; written all or none."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from test_realdata import LEG, write_log

from fes_gym.cli.common import Outputs
from fes_gym.datasets import ema
from fes_gym.identify import free_swings
from fes_gym.realdata import figures
from fes_gym.realdata.report import LABELS, _figures, figures_md
from fes_gym.realdata.session import MODELS, TrialResult
from fes_gym.swings import add_model


def walked(name: str, charge_mc: float, noise_floor_deg: float | None = 0.1, **nrmsd_pct) -> TrialResult:
    """A walked trial with made-up traces: a 6 s knee motion with an angle gap (NaN) and a forecast 2 deg off."""
    t = np.round(np.arange(0.0, 6.0, 0.01), 6)
    measured = 40.0 + 20.0 * np.sin(t)
    measured[200:230] = np.nan
    pw_q = np.where((t > 1.0) & (t < 4.0), 300.0, 0.0)
    traces = {"t_s": t, "pw_q_us": pw_q, "pw_h_us": 0.0 * t, "measured": measured,
              **{m: 40.0 + 20.0 * np.sin(t) + 2.0 for m in MODELS}}
    return TrialResult(
        trial=name, controller="pid", charge_before_mc=charge_mc,
        nrmsd_pct={m: nrmsd_pct.get(m, 10.0 + k) for k, m in enumerate(MODELS)}, forecast_capacity=0.8,
        in_sample_capacity=0.75, teaches_capacity=True, peak_recruitment=0.9, in_sample_nrmsd_pct=9.0, effects=[],
        heldout_nominal_nrmsd_pct=12.0, heldout_corrected_nrmsd_pct=11.0, unexplained=False, explanation="",
        angle_gaps=1, noise_floor_deg=noise_floor_deg, traces=traces)


def session_of(trials, rc=(), reported=()) -> dict:
    """What ``_figures`` reads of ``run_session``'s session: the trials, the identification, its recordings."""
    ident = SimpleNamespace(leg=LEG, extra={"free_swings": list(reported)})
    return {"trials": list(trials), "rc": list(rc), "ident": ident}


def released(tmp_path):
    """A recruitment-curve log with one release (a 1 s burst, then 6.5 s free) and the swings found in it."""
    t = np.round(np.arange(0.0, 8.0, 0.01), 6)
    write_log(tmp_path / "a_rc-quadriceps.mat", t, np.where((t > 0.5) & (t < 1.5), 400.0, 0.0), 1.0,
              np.random.default_rng(1))
    rec = ema.load(tmp_path / "a_rc-quadriceps.mat")
    return rec, free_swings([rec])[0]


def write_figures(session: dict, out):
    with Outputs() as outputs:
        outputs.folder(out)
        return _figures(session, out, outputs)


def test_each_walked_trial_gets_its_own_figure(tmp_path):
    trials = [walked("t1_pid", 0.0), walked("t2_openloop", 20.0, noise_floor_deg=None), walked("t3_pid", 45.0)]
    names = write_figures(session_of(trials), tmp_path / "out")
    assert names == ["trials/t1_pid.png", "trials/t2_openloop.png", "trials/t3_pid.png", "session.png"]
    assert all((tmp_path / "out" / n).stat().st_size > 0 for n in names)
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["session.png", "trials"]  # no swings.png
    text = figures_md(names)
    assert "`trials/<trial>.png` (3, one per walked trial" in text and "`session.png`" in text
    assert "swings.png" not in text and "trials.png" not in text


def test_the_residual_band_is_the_noise_floor_or_said_to_be_missing():
    with_floor = figures.trial_figure(walked("t1_pid", 0.0, noise_floor_deg=0.1), LABELS)
    ax, ax_pw, ax_res = with_floor.axes
    (band,) = ax_res.patches
    assert band.get_y() == pytest.approx(-0.2) and band.get_height() == pytest.approx(0.4)
    assert "noise floor (0.10 deg RMS)" in " ".join(t.get_text() for t in ax_res.get_legend().get_texts())
    without = figures.trial_figure(walked("t2_pid", 0.0, noise_floor_deg=None), LABELS)
    ax_res = without.axes[2]
    assert not ax_res.patches
    assert "noise floor not measured" in " ".join(t.get_text() for t in ax_res.get_legend().get_texts())
    assert ax.get_ylim()[0] > ax.get_ylim()[1]  # inverted: flexion down
    assert "t1_pid (pid)\nNRMSD" in ax.get_title() and "updated Hammerstein 15.0 %" in ax.get_title()


def test_a_model_far_off_does_not_flatten_the_measured_angle():
    trial = walked("t1_pid", 0.0)
    trial.traces["hammerstein_updated"] = trial.traces["hammerstein_updated"] * 100.0
    ax = figures.trial_figure(trial, LABELS).axes[0]
    assert max(ax.get_ylim()) < 80.0 and min(ax.get_ylim()) > 0.0  # the measured 20-60 deg, padded
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("leaves the axis" in t for t in labels if t.startswith("Hammerstein updated"))
    assert not any("leaves the axis" in t for t in labels if t.startswith("forecast"))
    trial.traces["forecast"] = trial.traces["forecast"] * 100.0  # the forecast widens the axis, by one range at most
    ax = figures.trial_figure(trial, LABELS).axes[0]
    assert 62.0 < max(ax.get_ylim()) < 110.0 and min(ax.get_ylim()) > 10.0


def test_an_absurd_nrmsd_does_not_flatten_the_others():
    trials = [walked("t1_pid", 0.0), walked("t2_pid", 20.0, hammerstein_updated=3964.4), walked("t3_pid", 45.0)]
    ax_nrmsd, ax_cap, ax_gain = figures.session_figure(trials, LABELS).axes
    top = ax_nrmsd.get_ylim()[1]
    assert 15.0 < top < 100.0  # the others (10-15 %) fill the axis
    assert [a.get_text() for a in ax_nrmsd.texts] == ["3964 % (off the axis)"]
    assert all(np.nanmax(line.get_ydata()) < top for line in ax_nrmsd.lines if len(line.get_ydata()) > 1)
    assert ax_cap.get_xlabel() == "" and "charge delivered" in ax_gain.get_xlabel()  # one charge axis, shared
    assert figures.nrmsd_axis_top([10.0, 12.0, 15.0, 40.0]) is None  # nothing absurd: the axis autoscales


def test_the_free_swings_identify_reported_are_drawn(tmp_path):
    rec, found = released(tmp_path)
    assert found, "the release swings"
    reported = [s.to_json() for s in add_model(found, LEG)]
    session = session_of([walked("t1_pid", 0.0)], rc=[rec], reported=reported)
    names = write_figures(session, tmp_path / "out")
    assert names[-1] == "swings.png" and (tmp_path / "out" / "swings.png").stat().st_size > 0
    assert "`swings.png` (each free swing" in figures_md(names)
    swings = figures.reported_swings(session["ident"], [rec])
    assert [s.t_start_s for s, _ in swings] == [s.t_start_s for s in found]
    ax = figures.swings_figure(swings, LEG).axes[0]
    assert f"measured {reported[0]['measured_hz']:.2f} Hz" in ax.get_title()
    assert f"model {reported[0]['model_hz']:.2f} Hz" in ax.get_title()
    # a swing identify did not report (here: none) is not drawn, and then there is no swings.png
    assert "swings.png" not in write_figures(session_of(session["trials"], rc=[rec]), tmp_path / "out2")


def test_a_failure_while_writing_leaves_no_partial_output(tmp_path, monkeypatch):
    def fails(*args):
        raise RuntimeError("drawing failed")

    monkeypatch.setattr(figures, "session_figure", fails)  # after every trial's figure is drawn
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="drawing failed"):
        write_figures(session_of([walked("t1_pid", 0.0), walked("t2_pid", 10.0)]), out)
    assert not out.exists() and not list(tmp_path.rglob("*.png*"))


def test_the_joint_accounts_courses_are_drawn():
    trials = [walked("t1_pid", 0.0), walked("t2_pid", 20.0), walked("t3_pid", 45.0)]

    def account(form, parameters):
        return {"chosen_form": form, "forms": {form: {"parameters": parameters}}, "named": []}

    capacity = account("capacity", {"capacity_ln0": math.log(0.5), "capacity_slope": -0.4})
    _, ax_cap, _ = figures.session_figure(trials, LABELS, capacity).axes
    line = next(ln for ln in ax_cap.lines if ln.get_label().startswith("joint account (capacity form"))
    x, y = line.get_xdata(), line.get_ydata()
    assert x[0] == 0.0 and x[-1] == 45.0 and abs(y[0] - 0.5) < 1e-9 and abs(y[-1] - 0.5 * math.exp(-0.18)) < 1e-9
    threshold = account("threshold", {"capacity_ln0": 0.0, "capacity_slope": 0.0, "threshold_us0": -40.0,
                                      "threshold_slope_us": 20.0})
    axes = figures.session_figure(trials, LABELS, threshold).axes
    assert len(axes) == 4 and "threshold" in axes[3].get_ylabel()
    y = next(ln for ln in axes[3].lines if ln.get_label().startswith("joint account")).get_ydata()
    assert abs(y[0] + 40.0) < 1e-9 and abs(y[-1] - (-40.0 + 20.0 * 0.45)) < 1e-9
    assert len(figures.session_figure(trials, LABELS).axes) == 3  # no account: as before


def test_a_hand_built_account_that_cannot_be_drawn_is_refused_in_one_error():
    trials = [walked("t1_pid", 0.0), walked("t2_pid", 20.0)]
    with pytest.raises(ValueError, match="its chosen form 'capacity' is not among its fitted forms"):
        figures.session_figure(trials, LABELS, {"chosen_form": "capacity", "forms": {}})
    broken = {"chosen_form": "capacity", "forms": {"capacity": {"parameters": {"capacity_ln0": float("nan")}}}}
    with pytest.raises(ValueError, match="capacity_ln0 and capacity_slope must be finite numbers, got nan and None"):
        figures.session_figure(trials, LABELS, broken)
