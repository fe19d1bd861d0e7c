"""The ``avhead fit HEAD`` window (the paper's Fig. 3), in PySide6.

The window shows the head rendered offscreen (pyrender, into a ``QLabel``) with Candide-3
overlaid as a wireframe and its projected control points (each Candide-3 vertex's assigned head
vertex, by the optimal unique assignment of :mod:`avhead.retarget.projection`) as red dots. Sliders
move and adapt Candide-3: rotation (degrees) and translation (in Candide-3 face heights) around
the pose the window was opened or loaded with, scale (x 0.5 to x 2 of it) and the 14 shape units
(-2 to 2). Every change redraws the overlay at once; the head image is re-rendered only when the
view (front / side angle) changes. What is edited lives in :mod:`avhead.face.fit_tool`.

Each slider shows its value beside it. Save writes the calibration JSON; Load reads one back
(the calibration's own numbers, not the sliders' rounded positions, so saving again gives the
same file). "Auto fit" runs :func:`avhead.face.calibration.auto_calibrate` in a worker thread
(the window keeps redrawing; the buttons wait until it is done). Closing the window with changes
not saved asks whether to save them. This module imports Qt: the command imports it only when
the window opens (``avhead fit`` without ``--auto``).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
from PySide6.QtCore import QObject, Qt, Signal
from PySide6.QtGui import QImage, QPixmap
from PySide6.QtWidgets import (
    QApplication,
    QFileDialog,
    QFormLayout,
    QHBoxLayout,
    QLabel,
    QMainWindow,
    QMessageBox,
    QPushButton,
    QScrollArea,
    QSlider,
    QVBoxLayout,
    QWidget,
)

from avhead.candide import Candide, load_candide
from avhead.face.calibration import (
    Calibration,
    candide_vertices,
    load_calibration,
    save_calibration,
)
from avhead.face.fit_tool import (
    POSE_SLIDERS,
    SHAPE_RANGE,
    SLIDER_STEPS,
    CalibrationEdit,
    fast_projection,
)

__all__ = ["FitWindow", "window_class", "run_fit_tool"]


def run_fit_tool(
    head,
    calibration: Calibration,
    *,
    output: Path,
    candide: Candide | None = None,
    screenshot: Path | None = None,
) -> int:
    """Open the tool (or, with ``screenshot``, render the window to a PNG and return).

    Parameters
    ----------
    head : Head
        The head to calibrate.
    calibration : Calibration
        The starting calibration.
    output : Path
        Where the edited calibration is saved (JSON).
    candide : Candide, optional
        The face model; default Candide-3 from the data folder.
    screenshot : Path, optional
        Render the window to this PNG file and return without running the tool.

    Returns
    -------
    int
        The Qt application's exit code (0 after a screenshot).
    """
    app = QApplication.instance() or QApplication([])
    window = FitWindow(head, calibration, candide=candide or load_candide(), output=output)
    window.show()
    if screenshot is not None:
        app.processEvents()
        window.grab().save(str(screenshot))
        window.close()
        return 0
    return int(app.exec())


class _AutoFitDone(QObject):
    """Carries the worker thread's result to the GUI thread (a queued signal)."""

    done = Signal(object)


class FitWindow(QMainWindow):
    """The calibration window; ``sliders`` maps slider names to ``QSlider`` widgets.

    Parameters
    ----------
    head : Head
        The head to calibrate.
    calibration : Calibration
        The calibration the window opens with (its pose is the sliders' anchor).
    candide : Candide
        The face model.
    output : Path
        Where Save writes the calibration (JSON).
    size : tuple of int
        Width and height of the head image in pixels.
    """

    def __init__(
        self, head, calibration: Calibration, *, candide: Candide, output: Path, size=(640, 480)
    ):
        super().__init__()
        from avhead.face.render import HeadRenderer, face_camera

        self.head = head
        self.output = Path(output)
        self.model = CalibrationEdit(calibration, candide)
        self.size_px = size
        self._used = np.unique(candide.faces)
        self._edges = _edges(candide.faces)
        self._base_camera = face_camera(calibration, candide, aspect=size[0] / size[1], fill=0.8)
        self._renderer = HeadRenderer(head, size=size, camera=self._base_camera, antialias=4)
        self._view = 0.0
        self._background = self._renderer.render()
        self.setWindowTitle(f"avhead fit - {head.source}")
        self.image = QLabel()
        self.image.setFixedSize(*size)
        self.status = QLabel()
        self._auto = _AutoFitDone()
        self._auto.done.connect(self._auto_fit_done)
        self._worker = None
        left = QVBoxLayout()
        left.addWidget(self.image)
        left.addWidget(self.status)
        left.addLayout(self._build_buttons())
        layout = QHBoxLayout()
        layout.addLayout(left)
        layout.addWidget(self._build_slider_panel(candide))
        central = QWidget()
        central.setLayout(layout)
        self.setCentralWidget(central)
        self._sync_sliders()
        self.redraw()
        self._saved_json = self.model.current().to_json()

    def _build_slider_panel(self, candide: Candide) -> QScrollArea:
        """The sliders (pose offsets, shape units, view angle), each with its value beside it."""
        self.sliders: dict[str, QSlider] = {}
        self.values: dict[str, QLabel] = {}  # each slider's value, shown beside it
        form = QFormLayout()
        rows = [(name, label, rng) for name, label, rng in POSE_SLIDERS]
        rows += [(unit, unit, SHAPE_RANGE) for unit in candide.shape_names]
        rows.append(("view", "view angle (deg)", (-90.0, 90.0)))
        for name, label, rng in rows:
            self.sliders[name] = self._slider(name, rng)
            self.values[name] = QLabel()
            self.values[name].setMinimumWidth(56)
            self.values[name].setAlignment(Qt.AlignRight | Qt.AlignVCenter)
            row = QHBoxLayout()
            row.addWidget(self.sliders[name], stretch=1)
            row.addWidget(self.values[name])
            form.addRow(label, row)
        panel = QWidget()
        panel.setLayout(form)
        scroll = QScrollArea()
        scroll.setWidget(panel)
        scroll.setWidgetResizable(True)
        scroll.setMinimumWidth(380)
        return scroll

    def _build_buttons(self) -> QHBoxLayout:
        buttons = QHBoxLayout()
        self.buttons: dict[str, QPushButton] = {}
        for text, slot in (
            ("Auto fit", self.auto_fit),
            ("Reset", self.reset),
            ("Load...", self._load_dialog),
            ("Save", self._save_clicked),
        ):
            b = QPushButton(text)
            b.clicked.connect(slot)
            buttons.addWidget(b)
            self.buttons[text] = b
        return buttons

    # ---------------------------------------------------------------- sliders
    def _slider(self, name, rng):
        s = QSlider(Qt.Horizontal)
        s.setRange(0, SLIDER_STEPS)
        s.setProperty("range", rng)
        s.valueChanged.connect(lambda _v, n=name: self._changed(n))
        return s

    @staticmethod
    def _to_value(slider) -> float:
        lo, hi = slider.property("range")
        return lo + (hi - lo) * slider.value() / SLIDER_STEPS

    @staticmethod
    def _to_position(slider, value: float) -> int:
        lo, hi = slider.property("range")
        return round((min(max(value, lo), hi) - lo) / (hi - lo) * SLIDER_STEPS)

    def _sync_sliders(self) -> None:
        """Put every slider where the model is, without emitting changes."""
        cal = self.model.calibration
        values = dict(self.model.offsets)
        values.update({u: cal.shape_units.get(u, 0.0) for u in self.model.candide.shape_names})
        values["view"] = self._view
        for name, slider in self.sliders.items():
            slider.blockSignals(True)
            slider.setValue(self._to_position(slider, values[name]))
            slider.blockSignals(False)
            self._show_value(name)

    def _show_value(self, name: str) -> None:
        value = self._to_value(self.sliders[name])
        self.values[name].setText(f"{value:+.2f}" if abs(value) < 10 else f"{value:+.1f}")

    def _changed(self, name: str) -> None:
        value = self._to_value(self.sliders[name])
        self._show_value(name)
        if name == "view":
            self.set_view(value)
            return
        if name in self.model.offsets:
            self.model.offsets[name] = value
        else:
            units = dict(self.model.calibration.shape_units)
            units[name] = round(value, 6)
            self.model.calibration = replace(self.model.calibration, shape_units=units)
        self.redraw()

    # ---------------------------------------------------------------- drawing
    def set_view(self, degrees: float) -> None:
        from avhead.face.render import Camera

        self._view = float(degrees)
        cam = self._base_camera
        target = np.asarray(cam.target)
        up = np.asarray(cam.up) / np.linalg.norm(cam.up)
        offset = np.asarray(cam.eye) - target
        a = math.radians(self._view)
        # Rodrigues rotation of the eye about the up axis through the target
        rotated = (
            offset * math.cos(a)
            + np.cross(up, offset) * math.sin(a)
            + up * (up @ offset) * (1 - math.cos(a))
        )
        self._renderer.set_camera(
            Camera(eye=tuple(target + rotated), target=cam.target, up=cam.up, yfov=cam.yfov)
        )
        self._background = self._renderer.render()
        self.redraw()

    def overlay(self) -> np.ndarray:
        """The current picture: head, Candide-3 wireframe and red control points."""
        from avhead.face.render import draw_wireframe

        cal = self.model.current()
        points = candide_vertices(cal, self.model.candide)
        dots = fast_projection(self.head, points, self._used)
        return draw_wireframe(
            self._background,
            points,
            self._edges,
            self._renderer.camera,
            dots=dots,
            dot_radius=2,
        )

    def redraw(self) -> None:
        frame = np.ascontiguousarray(self.overlay())
        h, w, _ = frame.shape
        image = QImage(frame.data, w, h, 3 * w, QImage.Format_RGB888).copy()
        self.image.setPixmap(QPixmap.fromImage(image))
        pose = self.model.pose()
        rx, ry, rz = np.degrees(pose.rotation)
        tx, ty, tz = pose.translation
        self.status.setText(
            f"rotation {rx:.1f} {ry:.1f} {rz:.1f} deg   scale {pose.scale:.4g}   "
            f"translation {tx:.4g} {ty:.4g} {tz:.4g}"
        )

    # ---------------------------------------------------------------- actions
    def calibration(self) -> Calibration:
        return self.model.current()

    def save(self, path: Path | None = None) -> Path:
        path = Path(path or self.output)
        save_calibration(self.model.current(), path)
        self._saved_json = self.model.current().to_json()
        self.status.setText(f"saved {path}")
        return path

    @property
    def unsaved(self) -> bool:
        """Whether the calibration differs from the last one saved or loaded."""
        return self.model.current().to_json() != self._saved_json

    def load(self, path: Path) -> None:
        self.model.set_calibration(load_calibration(path))
        self._sync_sliders()
        self.redraw()
        self._saved_json = self.model.current().to_json()
        self.status.setText(f"loaded {path}")

    def reset(self) -> None:
        self.model.offsets = dict.fromkeys(self.model.offsets, 0.0)
        self._sync_sliders()
        self.redraw()

    @property
    def auto_fit_running(self) -> bool:
        return self._worker is not None

    def auto_fit(self) -> None:
        """Start :func:`auto_calibrate` in a worker thread; the result replaces the
        calibration when it is done (the window stays responsive meanwhile)."""
        import threading

        from avhead.face import calibration as calibration_module

        if self._worker is not None:
            return
        head, candide = self.head, self.model.candide
        options = self.model.calibration.options

        def work():
            try:
                result = calibration_module.auto_calibrate(head, candide=candide, options=options)
            except Exception as exc:  # reported in the window, not lost in the thread
                result = exc
            self._auto.done.emit(result)

        for b in self.buttons.values():
            b.setEnabled(False)
        self.status.setText("Auto fit running…")
        self._worker = threading.Thread(target=work, name="avhead-auto-fit", daemon=True)
        self._worker.start()

    def _auto_fit_done(self, result) -> None:
        self._worker = None
        for b in self.buttons.values():
            b.setEnabled(True)
        if isinstance(result, Exception):
            self.status.setText(f"Auto fit failed: {result}")
            return
        self.model.set_calibration(result)
        self._sync_sliders()
        self.redraw()
        self.status.setText("Auto fit done (not saved yet)")

    def _save_clicked(self) -> None:
        self.save()

    def _load_dialog(self) -> None:
        from avhead.errors import AvheadError

        name, _ = QFileDialog.getOpenFileName(
            self, "Load calibration", str(self.output.parent), "Calibration (*.json)"
        )
        if name:
            try:
                self.load(Path(name))
            except AvheadError as exc:
                QMessageBox.warning(self, "avhead fit", str(exc))

    def ask_unsaved(self) -> str:
        """ "save", "discard" or "cancel" (a question box; tests replace it)."""
        B = QMessageBox.StandardButton
        answer = QMessageBox.question(
            self,
            "avhead fit",
            f"The calibration has changes that are not saved to {self.output}. Save them?",
            B.Save | B.Discard | B.Cancel,
            B.Save,
        )
        return {B.Save: "save", B.Discard: "discard"}.get(answer, "cancel")

    def closeEvent(self, event) -> None:
        if self.unsaved:
            answer = self.ask_unsaved()
            if answer == "cancel":
                event.ignore()
                return
            if answer == "save":
                self.save()
        if self._worker is not None:
            self._worker.join(30)
        self._renderer.close()
        super().closeEvent(event)


def _edges(faces: np.ndarray) -> np.ndarray:
    from avhead.face.render import triangle_edges

    return triangle_edges(faces)


def window_class():
    """The ``FitWindow`` class (for code that holds the module but not the name).

    Returns
    -------
    type
        The ``FitWindow`` class (a ``QMainWindow``).
    """
    return FitWindow
