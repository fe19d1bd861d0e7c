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
    win.ask_unsaved = lambda: "discard"  # closing at teardown must not wait for a question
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


def test_every_slider_shows_its_value(qtbot, head, candide, tmp_path):
    win = _window(qtbot, head, candide, tmp_path / "v.json")
    assert set(win.values) == set(win.sliders)
    win.sliders["ry"].setValue(700)
    assert win.values["ry"].text() == "+18.0"  # degrees of yaw
    win.sliders["Mouth width"].setValue(250)
    assert win.values["Mouth width"].text() == "-1.00"
    win.reset()
    assert win.values["ry"].text() == "+0.00"


def test_closing_with_unsaved_changes_asks(qtbot, head, candide, tmp_path):
    win = _window(qtbot, head, candide, tmp_path / "u.json")
    win.show()
    asked = []
    win.ask_unsaved = lambda: asked.append(1) or "cancel"
    win.close()  # nothing changed: no question
    assert asked == [] and not win.isVisible()
    win.show()
    win.sliders["rx"].setValue(600)
    assert win.unsaved
    win.close()
    assert asked == [1] and win.isVisible()  # cancelled: still open
    win.ask_unsaved = lambda: "save"
    win.close()
    assert not win.isVisible() and (tmp_path / "u.json").is_file() and not win.unsaved
    win.show()
    win.sliders["rx"].setValue(400)
    win.ask_unsaved = lambda: "discard"
    win.close()
    assert not win.isVisible()
    from avhead.face.calibration import load_calibration

    saved = load_calibration(tmp_path / "u.json")  # the discarded change is not in the file
    assert saved.to_json() != win.calibration().to_json()


def test_auto_fit_runs_in_a_worker_and_the_window_keeps_responding(
    qtbot, head, candide, tmp_path, monkeypatch
):
    import threading
    import time

    from PySide6.QtCore import QTimer

    import avhead.face.calibration as calibration_module
    from tests.avhead._synthetic_heads import true_calibration

    release = threading.Event()
    threads = []

    def slow_auto(head_, *, candide=None, options=None):
        threads.append(threading.current_thread().name)
        release.wait(5)
        return true_calibration(head_)

    monkeypatch.setattr(calibration_module, "auto_calibrate", slow_auto)
    win = _window(qtbot, head, candide, tmp_path / "a.json")
    win.sliders["rx"].setValue(900)
    ticks = []
    timer = QTimer()
    timer.timeout.connect(lambda: ticks.append(time.monotonic()))
    timer.start(10)
    win.auto_fit()
    assert win.auto_fit_running and not win.buttons["Save"].isEnabled()
    assert win.status.text() == "Auto fit running…"
    qtbot.wait(200)  # the event loop runs while the fit is busy
    assert len(ticks) >= 5
    win.sliders["view"].setValue(600)  # and the window still reacts
    release.set()
    qtbot.waitUntil(lambda: not win.auto_fit_running, timeout=5000)
    timer.stop()
    assert threads == ["avhead-auto-fit"]
    assert win.buttons["Save"].isEnabled() and win.sliders["rx"].value() == 500
    assert win.status.text() == "Auto fit done (not saved yet)"
