"""SPEC 5 files: round trip, metadata, optional columns, atomic and safe writing."""

import numpy as np
import pytest

from fes_gym import io
from fes_gym.io import ProtocolError, marked_recorded, read_protocol, write_protocol


def test_round_trip_with_metadata(tmp_path):
    t = np.round(np.arange(0, 1.001, 0.01), 10)
    pw = np.where(t < 0.5, 300.0, 0.0)
    path = write_protocol(tmp_path / "p.csv", t, pw, knee_angle_deg=90 - 10 * t,
                          metadata={"notes": "x", "subject": "S7L", "operator": "A"})
    lines = path.read_text().splitlines()
    assert lines[:3] == ["# subject: S7L", "# notes: x", "# operator: A"]
    assert lines[3] == "time_s,pw_quadriceps_us,pw_hamstrings_us,knee_angle_deg"
    p = read_protocol(path)
    np.testing.assert_allclose(p.t_s, t)
    np.testing.assert_array_equal(p.pw_q_us, pw)
    np.testing.assert_array_equal(p.pw_h_us, 0.0)
    np.testing.assert_allclose(p.knee_angle_deg, 90 - 10 * t, atol=1e-5)
    assert p.metadata["operator"] == "A" and p.dt_s == pytest.approx(0.01)


def test_missing_hamstrings_means_zero_and_empty_angle_means_protocol(tmp_path):
    path = tmp_path / "p.csv"
    path.write_text("time_s,pw_quadriceps_us,knee_angle_deg\n0.00,100,\n0.01,100,\n")
    p = read_protocol(path)
    assert p.knee_angle_deg is None and np.all(p.pw_h_us == 0)


@pytest.mark.parametrize(
    "text, where",
    [
        ("time_s,pw_quadriceps_us,knee_angle_deg\n0.00,100,90\n0.01,100,\n", ":3:3 (knee_angle_deg): empty"),
        ("time_s,pw_quadriceps_us\n0.00,100\n0.01,abc\n", ":3:2 (pw_quadriceps_us): not a number: 'abc'"),
        ("time_s,pw_quadriceps_us\n0.00,100\n0.01\n", ":3:1: 1 fields, the header has 2"),
        ("time_s,pw_quadriceps_us\n0.00,100\n", ":2:1: need at least two data rows"),
        ("time_s,pw_hamstrings_us\n0.00,100\n0.01,100\n", ":1:1: missing required column 'pw_quadriceps_us'"),
        ("time_s,pw_quadriceps_us,time_s\n0.00,100,0\n0.01,100,0\n", ":1:3: duplicate column 'time_s'"),
        ("# just a remark\ntime_s,pw_quadriceps_us\n0,0\n0.01,0\n", ":1:1: metadata line must read"),
        ("time_s,pw_quadriceps_us\n0,0\n\n0.01,0\n", ":3:1: blank line inside the data"),
        ("", ":1:1: no header row"),
    ],
)
def test_bad_files(tmp_path, text, where):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ProtocolError) as err:
        read_protocol(path)
    assert str(err.value).startswith(str(path)) and where in str(err.value)
    assert "\n" not in str(err.value)


def test_pw_limit_follows_the_leg(tmp_path):
    path = tmp_path / "p.csv"
    path.write_text("time_s,pw_quadriceps_us\n0.00,350\n0.01,350\n")
    assert read_protocol(path).pw_q_us.max() == 350
    with pytest.raises(ProtocolError, match="exceeds PW_max = 300 us"):
        read_protocol(path, pw_max_us=300)


def test_writer_refuses_unsafe_pw_and_leaves_no_file(tmp_path):
    t = np.arange(0, 0.1, 0.01)
    for bad in (np.full_like(t, 420.5), np.full_like(t, -1.0), np.full_like(t, np.nan)):
        with pytest.raises(ValueError, match="within \\[0, 420\\] us"):
            write_protocol(tmp_path / "out.csv", t, bad)
    assert list(tmp_path.iterdir()) == []


def test_reader_never_accepts_above_420_even_if_asked(tmp_path):
    path = tmp_path / "p.csv"
    path.write_text("time_s,pw_quadriceps_us\n0.00,421\n0.01,0\n")
    with pytest.raises(ProtocolError, match="exceeds PW_max = 420 us"):
        read_protocol(path, pw_max_us=1000)


def test_byte_order_mark_is_accepted(tmp_path):
    # spreadsheet programs often save UTF-8 with a BOM before the first "#" line
    path = tmp_path / "bom.csv"
    path.write_text("\ufeff# subject: S7L\ntime_s,pw_quadriceps_us\n0,0\n0.01,100\n", encoding="utf-8")
    proto = read_protocol(path)
    assert proto.metadata["subject"] == "S7L"
    assert list(proto.pw_q_us) == [0, 100]


def test_recordings_may_hold_pw_up_to_1000_us_protocols_not(tmp_path):
    path = tmp_path / "rec.csv"
    path.write_text("time_s,pw_quadriceps_us,knee_angle_deg\n0.00,500,90\n0.01,1000,89\n")
    with pytest.raises(ProtocolError, match=":2:2 \\(pw_quadriceps_us\\): pulse width 500 us exceeds PW_max = 420 us"):
        read_protocol(path)  # a protocol to deliver never holds more than 420 us
    rec = read_protocol(path, recording=True)
    assert rec.recorded_pw and rec.pw_above_safety_limit and list(rec.pw_q_us) == [500, 1000]
    path.write_text("time_s,pw_quadriceps_us,knee_angle_deg\n0.00,500,90\n0.01,1001,89\n")
    with pytest.raises(ProtocolError,
                       match=":3:2 \\(pw_quadriceps_us\\): pulse width 1001 us exceeds PW_max = 1000 us"):
        read_protocol(path, recording=True)


def test_writer_writes_a_recordings_pw_marked_as_recorded(tmp_path):
    t = np.arange(0, 0.1, 0.01)
    pw = np.full_like(t, 500.0)
    with pytest.raises(ValueError, match="within \\[0, 420\\] us"):
        write_protocol(tmp_path / "out.csv", t, pw, knee_angle_deg=90 + 0 * t)
    with pytest.raises(ValueError, match="within \\[0, 1000\\] us"):
        write_protocol(tmp_path / "out.csv", t, pw + 501, knee_angle_deg=90 + 0 * t, recorded_pw=True)
    assert list(tmp_path.iterdir()) == []
    path = write_protocol(tmp_path / "rec.csv", t, pw, knee_angle_deg=90 + 0 * t, metadata={"subject": "S6L"},
                          recorded_pw=True)
    back = read_protocol(path, recording=True)
    assert marked_recorded(back.metadata) and back.metadata["pw"].startswith("recorded")
    np.testing.assert_array_equal(back.pw_q_us, pw)
    with pytest.raises(ProtocolError, match="exceeds PW_max = 420 us"):
        read_protocol(path)  # the mark alone never lets a delivering reader accept it


def test_writer_formats_the_rows_block_by_block_as_each_cell_alone(tmp_path, monkeypatch):
    """Rows are formatted a block at a time (a day's lines at once took gigabytes): every row is written, each cell
    as its column's format says, an empty angle column (a protocol) between filled ones included."""
    monkeypatch.setattr(io, "WRITE_BLOCK_ROWS", 3)
    t = np.round(np.arange(0, 0.1, 0.01), 10)
    pw = np.arange(t.size) * 10.0
    for angle, cell in ((90.0 - t, "89.96000"), (np.full(t.size, np.nan), "")):
        path = write_protocol(tmp_path / "p.csv", t, pw, knee_angle_deg=angle, quadriceps_force_n=pw / 3.0)
        lines = path.read_text().splitlines()
        assert len(lines) == 1 + t.size and lines[5] == f"0.04,40,0,{cell},13.33333" and lines[-1].startswith("0.09,")


def test_json_the_commands_write_holds_no_nan_or_overflow():
    import json
    import math

    from fes_gym.io import json_text

    text = json_text({"a": math.nan, "b": [math.inf, 1.5, np.float64(-math.inf)], "c": np.float32(2.0),
                      "d": np.array([1, 2]), "e": np.bool_(True), "f": "x"}, indent=None)
    assert json.loads(text) == {"a": None, "b": [None, 1.5, None], "c": 2.0, "d": [1, 2], "e": True, "f": "x"}
    assert "NaN" not in text and "Infinity" not in text and text.endswith("\n")
