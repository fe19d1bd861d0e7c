import numpy as np
import pytest

from avhead.face.head import load_head

pytestmark = [pytest.mark.gui, pytest.mark.render]


@pytest.fixture(scope="module")
def candide(data_dir):
    from avhead.candide import load_candide

    return load_candide(data_dir / "candide3/candide3.wfm")


@pytest.fixture(scope="module")
def head(tmp_path_factory, candide):
    from tests.avhead._synthetic_heads import synthetic_head

    return load_head(synthetic_head(tmp_path_factory.mktemp("fit"), candide))


def _window(qtbot, head, candide, output):
    from avhead.face.fit_window import window_class
    from tests.avhead._synthetic_heads import true_calibration

    win = window_class()(
        head, true_calibration(head), candide=candide, output=output, size=(160, 120)
    )
    qtbot.addWidget(win)
    return win


def test_sliders_move_candide_and_redraw(qtbot, head, candide, tmp_path):
    win = _window(qtbot, head, candide, tmp_path / "cal.json")
    before = win.overlay()
    assert (before[..., 0] == 255).any()  # red control points drawn
    pose0 = win.calibration().pose
    win.sliders["ry"].setValue(700)  # -45 + 0.7 * 90 = +18 degrees of yaw
    win.sliders["tx"].setValue(600)
    win.sliders["Mouth width"].setValue(750)
    cal = win.calibration()
    assert np.degrees(cal.pose.rotation[1] - pose0.rotation[1]) == pytest.approx(18.0)
    assert cal.pose.translation[0] > pose0.translation[0]
    assert cal.shape_units["Mouth width"] == pytest.approx(1.0)
    assert cal.fit["method"] == "manual"
    assert not np.array_equal(win.overlay(), before)
    assert win.image.pixmap().width() == 160


def test_save_reload_gives_the_identical_file(qtbot, head, candide, tmp_path):
    win = _window(qtbot, head, candide, tmp_path / "a.json")
    win.sliders["rx"].setValue(420)
    win.sliders["scale"].setValue(530)
    win.sliders["Head height"].setValue(310)
    a = win.save()
    other = _window(qtbot, head, candide, tmp_path / "b.json")
    other.load(a)
    assert other.sliders["rx"].value() == 500  # sliders are offsets from the loaded pose
    assert other.sliders["Head height"].value() == 310
    b = other.save()
    assert a.read_bytes() == b.read_bytes()
    win.reset()
    assert win.sliders["rx"].value() == 500


def test_view_slider_rerenders(qtbot, head, candide, tmp_path):
    win = _window(qtbot, head, candide, tmp_path / "c.json")
    front = win._background.copy()
    win.sliders["view"].setValue(800)
    assert not np.array_equal(win._background, front)
