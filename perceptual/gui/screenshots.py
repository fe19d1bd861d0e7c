"""Screenshots of the experiment's screens at given window sizes, and a layout check.

Renders the real window offscreen (``QT_QPA_PLATFORM=offscreen`` works), walks it through the
set-up, participant, instruction, trial (a playing clip) and response screens of a throw-away
session, and saves each with ``QWidget.grab()``. :func:`layout_problems` lists response buttons
that are cut off or whose text does not fit, so a lab can check its own screen size::

    python -m perceptual.gui.screenshots STIMULI [--protocol P] -o docs/images \\
        --sizes 1280x720 1920x1080
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["capture_screens", "layout_problems", "main"]

SCREENS = ("setup", "participant", "instructions", "trial", "response")


def _wait_until(predicate: Callable[[], bool], timeout_s: float = 10.0) -> bool:
    from PySide6.QtWidgets import QApplication

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        QApplication.processEvents()
        if predicate():
            return True
        time.sleep(0.002)
    return False


def layout_problems(
    window: Any, grid: Any = None, *, size: tuple[int, int] | None = None
) -> list[str]:
    """Response buttons outside ``window``, too small, or with text that does not fit.

    ``grid`` defaults to the response grid of an :class:`ExperimentWindow`; ``size`` is the
    screen the window must fit (Qt grows a window to its layout's minimum size instead of
    shrinking its contents, so on a smaller screen the grid would be cut off by the screen).
    """
    grid = grid if grid is not None else window.response_page.grid
    problems = []
    if size is not None and (window.width() > size[0] or window.height() > size[1]):
        problems.append(
            f"the window needs {window.width()}x{window.height()}, more than {size[0]}x{size[1]}"
        )
    rect = window.rect()
    for label, button in grid.buttons.items():
        top_left = button.mapTo(window, button.rect().topLeft())
        bottom_right = button.mapTo(window, button.rect().bottomRight())
        if not (rect.contains(top_left) and rect.contains(bottom_right)):
            problems.append(f"button {label!r} is cut off by the window")
        metrics = button.fontMetrics()
        if metrics.horizontalAdvance(button.text()) >= button.width() - 4:
            problems.append(f"button {label!r}: text wider than the button")
        if metrics.height() >= button.height():
            problems.append(f"button {label!r}: text taller than the button")
        if button.font().pixelSize() < 16:
            problems.append(f"button {label!r}: font of {button.font().pixelSize()} px")
    return problems


def capture_screens(
    protocol: Any,
    stimulus_set: Any,
    out_dir: str | Path,
    *,
    sizes: Sequence[tuple[int, int]] = ((1280, 720), (1920, 1080)),
    prefix: str = "experiment",
    video_at: float = 0.45,
    max_bytes: int = 300_000,
) -> list[Path]:
    """Save ``<prefix>-<screen>-<W>x<H>.png`` for every screen and size; returns the paths.

    ``video_at`` is the fraction of the first clip at which the trial screen is grabbed.
    Images larger than ``max_bytes`` are re-saved with a 256-colour palette (0 = never).
    Raises ``RuntimeError`` when :func:`layout_problems` finds a problem.
    """
    from PySide6.QtCore import QEvent
    from PySide6.QtWidgets import QApplication

    from perceptual.gui.app import ensure_application
    from perceptual.gui.window import ExperimentWindow, Timing
    from perceptual.store import ResponseStore

    ensure_application()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    saved: list[Path] = []
    for width, height in sizes:
        with tempfile.TemporaryDirectory() as tmp:
            store = ResponseStore(Path(tmp) / "screens.sqlite")
            window = ExperimentWindow(
                protocol=protocol,
                stimulus_set=stimulus_set,
                store=store,
                participant="P-DEMO01",
                timing=Timing(fixation_ms=300, feedback_ms=300, iti_ms=50),
            )
            try:
                saved += _capture_one(
                    window, protocol, stimulus_set, out_dir, (width, height),
                    prefix=prefix, video_at=video_at, max_bytes=max_bytes,
                )  # fmt: skip
            finally:
                window.close()
                window.deleteLater()  # release the players before the next window
                QApplication.sendPostedEvents(None, QEvent.Type.DeferredDelete)
                _wait_until(lambda: False, 0.2)
                store.close()
    return saved


def _capture_one(window, protocol, stimulus_set, out_dir, size, *, prefix, video_at, max_bytes):
    width, height = size
    window.resize(width, height)
    window.show()
    saved = []

    def grab(screen: str) -> None:
        _wait_until(lambda: False, 0.15)  # let layouts and fonts settle
        path = out_dir / f"{prefix}-{screen}-{width}x{height}.png"
        window.grab().save(str(path))
        if max_bytes and path.stat().st_size > max_bytes:
            _shrink(path)
        saved.append(path)

    grab("setup")
    window.experimenter.proceed.click()
    page = window.participant_page
    for spec in protocol.participant_fields:
        widget = page.inputs[spec.name]
        if spec.kind == "choice":
            widget.setCurrentIndex(1)
        else:
            widget.setText("27" if spec.kind == "int" else "demo")
    grab("participant")
    page.start.click()
    if window.phase != "instructions":
        raise RuntimeError(f"could not start the demo session: {page.error.text()}")
    grab("instructions")
    window.message.default_action()
    _wait_until(lambda: window.phase == "clip" and window.player.frame_shown)
    trial = window.session.current
    duration = next((c.duration_s for c in stimulus_set.clips if c.id == trial.stimulus_id), 1.0)
    _wait_until(lambda: False, max(0.0, video_at * duration - 0.15))
    grab("trial")
    _wait_until(lambda: window.phase == "response")
    grab("response")
    problems = layout_problems(window, size=(width, height))
    if problems:
        raise RuntimeError(f"layout at {width}x{height}: " + "; ".join(problems))
    return saved


def _shrink(path: Path) -> None:
    from PIL import Image

    with Image.open(path) as image:
        small = image.convert("RGB").quantize(256)
    small.save(path, optimize=True)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Screenshots of the experiment's screens.")
    parser.add_argument("stimuli", help="stimulus-set folder")
    parser.add_argument("--protocol", help="protocol TOML (default: the manifest's)")
    parser.add_argument("-o", "--output", required=True, help="folder for the PNGs")
    parser.add_argument("--sizes", nargs="+", default=["1280x720", "1920x1080"])
    parser.add_argument("--prefix", default="experiment")
    args = parser.parse_args(argv)
    from perceptual.experiment import load_experiment

    exp = load_experiment(args.stimuli, args.protocol)
    sizes = [tuple(int(x) for x in s.lower().split("x")) for s in args.sizes]
    for path in capture_screens(
        exp.protocol, exp.stimulus_set, args.output, sizes=sizes, prefix=args.prefix
    ):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
