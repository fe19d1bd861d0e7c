"""The experiment's screens: response grid, participant form, message pages, experimenter page.

:class:`ResponseGrid` lays the response labels out as the protocol's grid (consonants as rows,
vowels as columns, :meth:`perceptual.protocol.ResponseSet.grid`), one button per label, with
headers that show each row's and column's key. Keyboard answers take two keys for a grid (the
consonant's key, then the vowel's: ``B`` ``A`` is "ba"; Backspace cancels the first key) and one
key for a plain list. Font sizes follow the widget's size, so the grid stays readable from
1280x720 to full HD and beyond.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QDoubleValidator, QFont, QIntValidator
from PySide6.QtWidgets import (
    QCheckBox,
    QComboBox,
    QFormLayout,
    QGridLayout,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QProgressBar,
    QPushButton,
    QSizePolicy,
    QVBoxLayout,
    QWidget,
)

from perceptual.response_keys import assign_keys, common_affix

__all__ = [
    "assign_keys",
    "ResponseGrid",
    "ResponsePage",
    "ParticipantPage",
    "MessagePage",
    "ExperimenterPage",
]


def _font(widget: QWidget, pixels: int, *, bold: bool = False) -> QFont:
    font = QFont(widget.font())
    font.setPixelSize(max(8, int(pixels)))
    font.setBold(bold)
    return font


class ResponseGrid(QWidget):
    """One button per response label, laid out as the protocol's grid, with key shortcuts."""

    #: (label, input) with input "mouse" or "key"
    answered = Signal(str, str)

    def __init__(self, response: Any, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.response = response
        self.rows: tuple[str, ...] = tuple(response.rows)
        self.columns: tuple[str, ...] = tuple(response.columns)
        self.is_grid = bool(self.rows and self.columns)
        self.layout_grid: list[list[str]] = response.grid()
        self.buttons: dict[str, QPushButton] = {}
        self.headers: list[QLabel] = []
        self._pending_row: str | None = None
        self._correct: str | None = None
        self.cell: dict[tuple[str, str], str] = {}
        self.label_row: dict[str, str] = {}
        if self.is_grid:
            for r, row_labels in enumerate(self.layout_grid):
                for c, label in enumerate(row_labels):
                    self.cell[(self.rows[r], self.columns[c])] = label
                    self.label_row[label] = self.rows[r]
        layout = QGridLayout(self)
        layout.setSpacing(8)
        offset = 1 if self.is_grid else 0
        if self.is_grid:
            self.row_keys = assign_keys(self.rows)
            self.column_keys = assign_keys(self.columns)
            self.label_keys: dict[str, str] = {}
            for c, col in enumerate(self.columns):
                texts = [self._text(row[c]) for row in self.layout_grid if c < len(row)]
                text = common_affix(texts, suffix=True) or col
                head = self._header(text, self.column_keys.get(col))
                layout.addWidget(head, 0, c + 1)
            for r, row in enumerate(self.rows):
                texts = [self._text(label) for label in self.layout_grid[r]]
                text = common_affix(texts, suffix=False) or row
                head = self._header(text, self.row_keys.get(row))
                layout.addWidget(head, r + 1, 0)
        else:
            self.row_keys, self.column_keys = {}, {}
            self.label_keys = assign_keys(list(response.labels))
        for r, row_labels in enumerate(self.layout_grid):
            for c, label in enumerate(row_labels):
                text = self._text(label)
                key = self.label_keys.get(label)
                if key and not text.lower().startswith(key):
                    text = f"{text}  [{key.upper()}]"
                button = QPushButton(text, self)
                button.setObjectName(f"response-{label}")
                button.setFocusPolicy(Qt.FocusPolicy.TabFocus)
                button.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
                button.setProperty("label", label)
                button.clicked.connect(lambda _=False, lab=label: self._answer(lab, "mouse"))
                layout.addWidget(button, r + offset, c + offset)
                self.buttons[label] = button
        self._apply_style()

    def _text(self, label: str) -> str:
        return self.response.text(label) if hasattr(self.response, "text") else label

    def _header(self, text: str, key: str | None) -> QLabel:
        label = QLabel(self)
        label.setAlignment(Qt.AlignmentFlag.AlignCenter)
        label.setProperty("base_text", text)
        label.setProperty("key", key or "")
        label.setSizePolicy(QSizePolicy.Policy.Preferred, QSizePolicy.Policy.Preferred)
        self.headers.append(label)
        return label

    # -- input --------------------------------------------------------------------------------

    def _answer(self, label: str, how: str) -> None:
        if not self.isEnabled():
            return
        self._pending_row = None
        self._apply_style()
        self.answered.emit(label, how)

    def mark_correct(self, label: str | None) -> None:
        """Outline the correct answer's button in green (practice feedback); ``None`` clears."""
        self._correct = label
        self._apply_style()

    def handle_key(self, text: str, *, backspace: bool = False) -> bool:
        """Interpret one key press; returns True when it was used."""
        if not self.isEnabled():
            return False
        if backspace:
            used = self._pending_row is not None
            self._pending_row = None
            self._apply_style()
            return used
        key = (text or "").lower()
        if not key:
            return False
        if not self.is_grid:
            label = next((lab for lab, k in self.label_keys.items() if k == key), None)
            if label is None:
                return False
            self._answer(label, "key")
            return True
        if self._pending_row is not None:
            col = next((c for c, k in self.column_keys.items() if k == key), None)
            label = self.cell.get((self._pending_row, col)) if col is not None else None
            if label is not None:
                self._answer(label, "key")
                return True
        row = next((r for r, k in self.row_keys.items() if k == key), None)
        if row is not None:
            self._pending_row = row
            self._apply_style()
            return True
        return False

    @property
    def pending_row(self) -> str | None:
        return self._pending_row

    def reset(self) -> None:
        self._pending_row = None
        self._correct = None
        self._apply_style()

    # -- looks --------------------------------------------------------------------------------

    def resizeEvent(self, event) -> None:
        super().resizeEvent(event)
        self._apply_style()

    def _apply_style(self) -> None:
        n_rows = len(self.layout_grid) + (1 if self.is_grid else 0)
        n_cols = max(len(r) for r in self.layout_grid) + (1 if self.is_grid else 0)
        cell_h = max(1, self.height()) / max(1, n_rows)
        cell_w = max(1, self.width()) / max(1, n_cols)
        longest = max(len(b.text()) for b in self.buttons.values())
        px = min(cell_h * 0.5, cell_w * 1.2 / max(2, longest), 72)
        button_font = _font(self, px, bold=True)
        head_font = _font(self, px * 0.8)
        for label, button in self.buttons.items():
            button.setFont(button_font)
            selected = (
                self._pending_row is not None and self.label_row.get(label) == self._pending_row
            )
            if label == self._correct:
                style = "QPushButton { background: #c8f0cf; border: 4px solid #1b7f2a; }"
            elif selected:
                style = "QPushButton { background: #fff3b0; border: 3px solid #c89b00; }"
            else:
                style = ""
            if button.styleSheet() != style:
                # Only when it changes: a style sheet change connects and disconnects Qt
                # signals, which takes Qt's signal lock while this thread holds Python's GIL;
                # QtMultimedia's audio thread can hold that lock and wait for the GIL when it
                # tears a clip's audio sink down (a deadlock seen once in a real-window run).
                button.setStyleSheet(style)
        for head in self.headers:
            head.setFont(head_font)
            key = head.property("key")
            base = head.property("base_text")
            small = max(8, int(px * 0.5))
            hint = f"<br><span style='font-size:{small}px; color:#555'>key {key.upper()}</span>"
            head.setText(f"<b>{base}</b>{hint if key else ''}")


class ResponsePage(QWidget):
    """The response screen: prompt, the grid, feedback line and progress."""

    def __init__(self, response: Any, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.grid = ResponseGrid(response, self)
        # The page itself takes the focus when it appears (Tab moves into the grid): a focused
        # answer button would be pressed by a stray Space.
        self.setFocusPolicy(Qt.FocusPolicy.StrongFocus)
        question = (
            "Which syllable did you perceive?" if self.grid.is_grid else "What did you perceive?"
        )
        self.prompt = QLabel(question, self)
        self.prompt.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.feedback = QLabel("", self)
        self.feedback.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.feedback.setObjectName("feedback")
        self.progress_label = QLabel("", self)
        self.progress = QProgressBar(self)
        self.progress.setTextVisible(False)
        self.help = QLabel(
            "Click your answer, or type its consonant key then its vowel key (Backspace to cancel)."
            if self.grid.is_grid
            else "Click your answer, or press its key.",
            self,
        )
        self.help.setAlignment(Qt.AlignmentFlag.AlignCenter)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(24, 12, 24, 12)
        layout.addWidget(self.prompt)
        layout.addWidget(self.grid, stretch=1)
        layout.addWidget(self.feedback)
        bottom = QHBoxLayout()
        bottom.addWidget(self.help, stretch=3)
        bottom.addWidget(self.progress_label)
        bottom.addWidget(self.progress, stretch=1)
        layout.addLayout(bottom)

    def set_progress(self, text: str, done: int, total: int) -> None:
        self.progress_label.setText(text)
        self.progress.setRange(0, max(1, total))
        self.progress.setValue(done)

    def resizeEvent(self, event) -> None:
        super().resizeEvent(event)
        h = self.height()
        self.prompt.setFont(_font(self, h * 0.035, bold=True))
        self.feedback.setFont(_font(self, h * 0.035, bold=True))
        for w in (self.help, self.progress_label):
            w.setFont(_font(self, max(16, h * 0.024)))


class MessagePage(QWidget):
    """A title, a text and buttons (instructions, breaks, confirmation, the end screen)."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.title = QLabel("", self)
        self.title.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.title.setWordWrap(True)
        self.body = QLabel("", self)
        self.body.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.body.setWordWrap(True)
        self.body.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        self._buttons = QHBoxLayout()
        self._buttons.addStretch(1)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(80, 40, 80, 40)
        layout.addStretch(1)
        layout.addWidget(self.title)
        layout.addSpacing(24)
        layout.addWidget(self.body)
        layout.addSpacing(36)
        layout.addLayout(self._buttons)
        layout.addStretch(1)
        self.buttons: list[QPushButton] = []
        self.default_action = None
        self.default_button: QPushButton | None = None

    def show_message(
        self, title: str, body: str, buttons: Sequence[tuple[str, Any]], *, default: int = 0
    ) -> None:
        """Set the texts and the buttons ``(text, callback)``; Space/Enter runs ``default``."""
        self.title.setText(title)
        self.body.setText(body)
        for b in self.buttons:
            self._buttons.removeWidget(b)
            b.hide()  # at once: deleteLater waits for the event loop
            b.deleteLater()
        self.buttons = []
        while self._buttons.count():
            self._buttons.takeAt(0)
        self._buttons.addStretch(1)
        for text, callback in buttons:
            button = QPushButton(text, self)
            button.setFocusPolicy(Qt.FocusPolicy.StrongFocus)
            button.clicked.connect(lambda _=False, cb=callback: cb())
            button.setMinimumHeight(48)
            button.setMinimumWidth(180)
            self._buttons.addWidget(button)
            self.buttons.append(button)
        self._buttons.addStretch(1)
        self.default_action = buttons[default][1] if buttons else None
        self.default_button = self.buttons[default] if buttons else None
        if self.default_button is not None:
            self.default_button.setDefault(True)
        self._restyle()

    def button(self, text: str) -> QPushButton:
        return next(b for b in self.buttons if b.text() == text)

    def resizeEvent(self, event) -> None:
        super().resizeEvent(event)
        self._restyle()

    def _restyle(self) -> None:
        h = max(400, self.height())
        self.title.setFont(_font(self, h * 0.05, bold=True))
        self.body.setFont(_font(self, h * 0.03))
        for b in self.buttons:
            b.setFont(_font(self, h * 0.028))


class ParticipantPage(QWidget):
    """Participant id (pseudonymous), the protocol's fields, resume, and Start."""

    submitted = Signal(str, dict, bool)  # participant, fields, resume

    def __init__(
        self,
        fields: Sequence[Any],
        *,
        participant: str = "",
        resume: bool = False,
        parent: QWidget | None = None,
    ) -> None:
        super().__init__(parent)
        self.fields = tuple(fields)
        self.title = QLabel("New participant", self)
        self.title.setAlignment(Qt.AlignmentFlag.AlignCenter)
        form = QFormLayout()
        form.setLabelAlignment(Qt.AlignmentFlag.AlignRight)
        # No input mask: a name typed here must be refused with a message, not silently turned
        # into a code ("John Smith" -> "JohnSmith"). The code is checked on Start.
        self.participant = QLineEdit(participant, self)
        self.participant.setObjectName("participant")
        self.participant.setToolTip("A pseudonymous code, never a name")
        form.addRow("Participant code", self.participant)
        self.inputs: dict[str, QWidget] = {}
        for spec in self.fields:
            widget: QWidget
            if spec.kind == "choice":
                widget = QComboBox(self)
                widget.addItem("")
                widget.addItems(list(spec.choices))
            else:
                widget = QLineEdit(self)
                if spec.kind == "int":
                    widget.setValidator(QIntValidator(0, 10_000, widget))
            widget.setObjectName(f"field-{spec.name}")
            form.addRow(spec.label + ("" if spec.required else " (optional)"), widget)
            self.inputs[spec.name] = widget
            if isinstance(widget, QLineEdit):
                widget.textChanged.connect(self._clear_error)
            else:
                widget.currentIndexChanged.connect(self._clear_error)
        self.participant.textChanged.connect(self._clear_error)
        self.resume = QCheckBox("Continue this participant's interrupted session", self)
        self.resume.setChecked(resume)
        self.resume.toggled.connect(self._clear_error)
        self.error = QLabel("", self)
        self.error.setObjectName("error")
        self.error.setStyleSheet("color: #b00020")
        self.error.setWordWrap(True)
        self.start = QPushButton("Start", self)
        self.start.setMinimumHeight(44)
        self.start.clicked.connect(self._submit)
        box = QWidget(self)
        inner = QVBoxLayout(box)
        inner.addWidget(self.title)
        inner.addSpacing(16)
        inner.addLayout(form)
        inner.addWidget(self.resume)
        inner.addWidget(self.error)
        inner.addWidget(self.start)
        box.setMaximumWidth(720)
        self._box = box
        outer = QVBoxLayout(self)
        outer.addStretch(1)
        row = QHBoxLayout()
        row.addStretch(1)
        row.addWidget(box, stretch=4)
        row.addStretch(1)
        outer.addLayout(row)
        outer.addStretch(1)

    def values(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for spec in self.fields:
            widget = self.inputs[spec.name]
            text = widget.currentText() if isinstance(widget, QComboBox) else widget.text().strip()
            if text == "":
                continue
            out[spec.name] = int(text) if spec.kind == "int" else text
        return out

    def keyPressEvent(self, event) -> None:
        # Return in any field submits the form, and stops there: the same key must not also
        # press the next screen's default button.
        if event.key() in (Qt.Key.Key_Return, Qt.Key.Key_Enter):
            event.accept()
            self._submit()
            return
        super().keyPressEvent(event)

    def _clear_error(self, *_args) -> None:
        self.error.setText("")

    def set_resume(self, participant: str, text: str, info: Mapping[str, Any]) -> None:
        """Show the page as "Continue P07 — trial 10 of 324" with the stored fields, read-only."""
        self.title.setText(text)
        self.participant.setText(participant)
        self.participant.setReadOnly(True)
        self.resume.setChecked(True)
        for spec in self.fields:
            widget = self.inputs[spec.name]
            value = info.get(spec.name)
            if isinstance(widget, QComboBox):
                if value is not None:
                    widget.setCurrentText(str(value))
                widget.setEnabled(False)
            else:
                widget.setText("" if value is None else str(value))
                widget.setReadOnly(True)
        self.start.setText(f"Continue {participant}")

    def _submit(self) -> None:
        from avhead.errors import AvheadError
        from perceptual.store import validate_participant_id

        raw = self.participant.text()
        participant = raw.strip()
        values = self.values()
        resume = self.resume.isChecked()
        if not participant:
            self.show_error("Enter a participant code.")
            return
        try:
            validate_participant_id(participant)
        except AvheadError:
            self.show_error(
                f"“{participant}” is not a pseudonymous code: use 1-32 letters, digits, '.', '_' "
                "or '-' (e.g. P07), never a name."
            )
            return
        if not resume:
            missing = [s.label for s in self.fields if s.required and s.name not in values]
            if missing:
                self.show_error("Please fill in: " + ", ".join(missing) + ".")
                return
        self.show_error("")
        self.submitted.emit(participant, values, resume)

    def show_error(self, text: str) -> None:
        self.error.setText(text)

    def resizeEvent(self, event) -> None:
        super().resizeEvent(event)
        h = max(400, self.height())
        self.title.setFont(_font(self, h * 0.045, bold=True))
        for w in self.findChildren(QWidget):
            if w is not self.title:
                w.setFont(_font(self, max(16, h * 0.026)))
        self._box.setMaximumWidth(max(720, int(self.width() * 0.55)))


class ExperimenterPage(QWidget):
    """Before the participant sits down: what will run, the audio output, the level check."""

    def __init__(
        self, info: Mapping[str, str], parent: QWidget | None = None, *, warning: str = ""
    ) -> None:
        super().__init__(parent)
        self.title = QLabel("Experimenter: set-up and level check", self)
        self.title.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.info = QLabel(
            "<table cellspacing=6>"
            + "".join(
                f"<tr><td align=right><b>{k}</b></td><td>{v}</td></tr>" for k, v in info.items()
            )
            + "</table>",
            self,
        )
        self.info.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        #: red line when the session will be silent (no audio device, ``--allow-silent``)
        self.warning = QLabel(warning, self)
        self.warning.setObjectName("warning")
        self.warning.setStyleSheet("color: #b00020; font-weight: bold")
        self.warning.setWordWrap(True)
        self.warning.setVisible(bool(warning))
        self.hint = QLabel(
            "Play the calibration noise (the stimulus set's reference noise, at the level the "
            "clips use) and set the system volume so that it reaches the presentation level at "
            "the listener's ear; measure it with a sound level meter and enter the reading. "
            "Do not change the volume afterwards.",
            self,
        )
        self.hint.setWordWrap(True)
        self.play = QPushButton("Play calibration noise", self)
        self.play.setCheckable(True)
        self.status = QLabel("", self)
        self.level = QLineEdit(self)
        self.level.setObjectName("level")
        self.level.setPlaceholderText("e.g. 65.0 (empty: not calibrated)")
        validator = QDoubleValidator(0.0, 140.0, 1, self.level)
        validator.setNotation(QDoubleValidator.Notation.StandardNotation)
        self.level.setValidator(validator)
        self.weighting = QComboBox(self)
        self.weighting.setObjectName("weighting")
        self.weighting.addItems(["A", "Z"])
        self.weighting.setToolTip("the sound level meter's frequency weighting: A or Z (flat)")
        self.proceed = QPushButton("Continue to the participant screen", self)
        for b in (self.play, self.proceed):
            b.setMinimumHeight(44)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(80, 40, 80, 40)
        layout.addStretch(1)
        layout.addWidget(self.title)
        layout.addSpacing(16)
        layout.addWidget(self.info, alignment=Qt.AlignmentFlag.AlignHCenter)
        layout.addWidget(self.warning)
        layout.addSpacing(16)
        layout.addWidget(self.hint)
        row = QHBoxLayout()
        row.addWidget(self.play)
        row.addWidget(self.status, stretch=1)
        layout.addLayout(row)
        level_row = QHBoxLayout()
        self.level_label = QLabel("Measured level (dB SPL)", self)
        self.level_label.setBuddy(self.level)
        level_row.addWidget(self.level_label)
        level_row.addWidget(self.level, stretch=1)
        self.weighting_label = QLabel("weighting", self)
        self.weighting_label.setBuddy(self.weighting)
        level_row.addWidget(self.weighting_label)
        level_row.addWidget(self.weighting)
        layout.addLayout(level_row)
        layout.addSpacing(16)
        layout.addWidget(self.proceed)
        layout.addStretch(1)

    def keyPressEvent(self, event) -> None:
        if event.key() in (Qt.Key.Key_Return, Qt.Key.Key_Enter) and (
            self.focusWidget() is self.level
        ):
            event.accept()  # Return in the level field goes on, once
            self.proceed.click()
            return
        super().keyPressEvent(event)

    def level_entry(self) -> tuple[float, str] | None:
        """(dB SPL, "A" or "Z") as entered, or ``None`` when the field is empty."""
        text = self.level.text().strip().replace(",", ".")
        if not text:
            return None
        return float(text), self.weighting.currentText()

    def resizeEvent(self, event) -> None:
        super().resizeEvent(event)
        h = max(400, self.height())
        self.title.setFont(_font(self, h * 0.045, bold=True))
        for w in (
            self.info, self.warning, self.hint, self.play, self.status, self.proceed, self.level,
            self.weighting, self.level_label, self.weighting_label,
        ):  # fmt: skip
            w.setFont(_font(self, max(16, h * 0.024)))
