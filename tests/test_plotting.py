"""fes_gym.plotting.save_figure: every committed figure a palette PNG, other formats as their suffix names."""

import io

import numpy as np
import pytest
from matplotlib.figure import Figure
from PIL import Image

from fes_gym.errors import InputError
from fes_gym.plotting import palette_png, save_figure


def _figure() -> Figure:
    fig = Figure(figsize=(4, 3))
    ax = fig.add_subplot()
    t = np.linspace(0.0, 10.0, 500)
    for k in range(5):
        ax.plot(t, np.sin(t + k), label=f"line {k}")
    ax.legend()
    return fig


def test_a_png_is_a_palette_png_of_the_same_picture(tmp_path):
    fig = _figure()
    rendered = io.BytesIO()
    fig.savefig(rendered, format="png", dpi=80)
    save_figure(fig, tmp_path / "a.png", dpi=80)
    data = (tmp_path / "a.png").read_bytes()
    assert data == palette_png(rendered.getvalue()) and len(data) < len(rendered.getvalue())
    with Image.open(tmp_path / "a.png") as saved, Image.open(rendered) as full:
        assert saved.mode == "P" and saved.size == full.size == (320, 240)
        error = np.abs(np.asarray(saved.convert("RGB"), float) - np.asarray(full.convert("RGB"), float))
    assert error.mean() < 1.0 and np.quantile(error, 0.999) < 40.0  # the palette drops colours, not lines


def test_a_file_object_takes_a_png_and_another_suffix_its_own_format(tmp_path):
    fig = _figure()
    buf = io.BytesIO()
    save_figure(fig, buf, dpi=60)
    assert buf.getvalue()[:8] == b"\x89PNG\r\n\x1a\n"
    save_figure(fig, tmp_path / "a.pdf", dpi=60)
    assert (tmp_path / "a.pdf").read_bytes()[:5] == b"%PDF-"


@pytest.mark.parametrize("dpi", [0, -5, 10 ** 6, float("nan")])
def test_a_dpi_beyond_its_range_is_refused_naming_it(tmp_path, dpi):
    with pytest.raises(InputError, match="save_figure: dpi = .*: must be in \\[1, 1200\\]"):
        save_figure(_figure(), tmp_path / "a.pdf", dpi=dpi)
    assert not list(tmp_path.iterdir())


def test_a_path_with_no_suffix_is_refused_not_saved_under_another_name(tmp_path):
    with pytest.raises(InputError, match="no suffix"):
        save_figure(_figure(), tmp_path / "figure", dpi=50)
    assert not list(tmp_path.iterdir())  # matplotlib alone writes figure.png


def test_an_upper_case_png_is_a_palette_png_too(tmp_path):
    save_figure(_figure(), tmp_path / "a.PNG", dpi=50)
    with Image.open(tmp_path / "a.PNG") as saved:
        assert saved.mode == "P"
