"""A report folder built section by section, in the manner of MNE's ``Report.add_*``.

A :class:`ReportBuilder` collects the HTML of a self-contained ``report.html`` (images embedded)
and the files written beside it, in the order sections are added; :meth:`ReportBuilder.finish`
writes the page. Reports (:mod:`analysis.report`, :mod:`analysis.model_report`) are a list of
section functions, each adding its headings, tables, figures and data files, so that a new
analysis is a new section, not an edit inside one long function.
"""

from __future__ import annotations

import base64
import html
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from analysis import tables
from avhead._atomic import atomic_write_text

__all__ = ["ReportBuilder", "html_page", "embedded_image"]

CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;max-width:1100px;
margin:2em auto;padding:0 1em;color:#222;line-height:1.45}
h1{font-size:1.6em}
h2{font-size:1.25em;border-bottom:1px solid #ddd;padding-bottom:.2em;margin-top:2em}
h3{font-size:1.05em}
table.avhead{border-collapse:collapse;margin:.6em 0 1.2em;font-size:.9em}
table.avhead caption{caption-side:top;text-align:left;font-weight:600;padding-bottom:.3em}
table.avhead th,table.avhead td{border-bottom:1px solid #ddd;padding:.25em .7em;text-align:right}
table.avhead th:first-child{text-align:left}
table.avhead thead th{border-bottom:2px solid #888}
img{max-width:100%;height:auto}
.note{color:#555;font-size:.9em}
.warning{background:#fff3cd;border-left:4px solid #c90;padding:.5em .8em}
.banner{background:#fde2e1;border:2px solid #c0392b;color:#7b241c;font-weight:700;
padding:.5em .8em;letter-spacing:.05em}
code{background:#f4f4f4;padding:0 .2em}
"""


def html_page(title: str, body: str) -> str:
    """A standalone HTML page with the reports' style.

    Parameters
    ----------
    title : str
        Page title (escaped).
    body : str
        HTML of the body (inserted as is).

    Returns
    -------
    str
        The whole HTML document.
    """
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{html.escape(title)}</title><style>{CSS}</style></head><body>\n{body}\n"
        "</body></html>\n"
    )


def embedded_image(path: Path, alt: str) -> str:
    """An ``<img>`` with the PNG at ``path`` embedded (base64).

    Parameters
    ----------
    path : pathlib.Path
        A PNG file.
    alt : str
        The image's alternative text (escaped).

    Returns
    -------
    str
        A ``<p>`` holding the ``<img>``.
    """
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    return f'<p><img alt="{html.escape(alt)}" src="data:image/png;base64,{data}"></p>'


@dataclass(frozen=True)
class _PendingImage:
    """An image whose file a figure worker may still be writing: embedded when the page is."""

    path: Path
    alt: str


class ReportBuilder:
    """The page and files of a report folder, added in order.

    Parameters
    ----------
    folder : Path
        The (temporary) folder the files go to; see :func:`avhead.validation.atomic_folder`.
    title : str
        The page title (also its ``<h1>`` when :meth:`add_title` is called).
    workers : analysis.figure_workers.FigureWorkers or None, optional
        Where figures are saved (forked children); None: in this process, at once.
    """

    def __init__(self, folder: Path, *, title: str, workers=None):
        self.folder = Path(folder)
        self.title = title
        self.workers = workers
        self.body: list[str | _PendingImage] = []
        self.files: list[str] = []

    # -- page content -------------------------------------------------------------------
    def add_title(self, text: str | None = None) -> None:
        self.body.append(f"<h1>{html.escape(text or self.title)}</h1>")

    def add_section(self, heading_html: str) -> None:
        """A second-level heading (HTML: callers escape their own text)."""
        self.body.append(f"<h2>{heading_html}</h2>")

    def add_html(self, fragment: str) -> None:
        self.body.append(fragment)

    def add_note(self, fragment_html: str) -> None:
        self.body.append(f'<p class="note">{fragment_html}</p>')

    def add_banner(self, text: str) -> None:
        """A prominent line at this point of the page (e.g. ``SIMULATED``)."""
        self.body.append(f'<p class="banner">{html.escape(text)}</p>')

    def add_list(self, heading: str, items: Iterable[str]) -> None:
        items = list(items)
        if items:
            self.add_section(html.escape(heading))
            self.body.append(
                "<ul>" + "".join(f"<li>{html.escape(i)}</li>" for i in items) + "</ul>"
            )

    def add_table(self, frame: pd.DataFrame, *, caption: str, **html_options) -> None:
        """A table on the page (:func:`analysis.tables.to_html` options)."""
        self.body.append(tables.to_html(frame, caption=caption, **html_options))

    def add_image(self, name: str, alt: str) -> None:
        """An image file of the folder (written before), embedded on the page."""
        self.body.append(embedded_image(self.folder / name, alt))

    # -- files ---------------------------------------------------------------------------
    def add_file(self, name: str, text: str) -> None:
        atomic_write_text(self.folder / name, text)
        self.files.append(name)

    def add_csvs(self, frames: Mapping[str, pd.DataFrame]) -> None:
        for name, frame in frames.items():
            self.add_file(name, frame.to_csv(index=False, lineterminator="\n"))

    def add_figure(
        self,
        fig,
        stem: str,
        *,
        alt: str | None = None,
        formats: tuple[str, ...] = ("png",),
        save: Callable | None = None,
    ) -> str:
        """Save a matplotlib figure as ``stem.<format>``; embed its PNG when ``alt`` is given.

        With :attr:`workers` the files are written by a forked child, complete by the time
        :meth:`finish` has waited for it (the page embeds the PNG then). Returns the PNG's name.
        """
        from analysis import figures

        save = save or figures.save_figure
        if self.workers is None:
            save(fig, self.folder / stem, formats=formats)
        else:
            self.workers.submit(save, fig, self.folder / stem, formats=formats)
        self.files += [f"{stem}.{ext}" for ext in formats]
        if alt is not None:
            self.body.append(_PendingImage(self.folder / f"{stem}.png", alt))
        return f"{stem}.png"

    def finish(self, *, footer_html: str | None = None, name: str = "report.html") -> None:
        """Write the page (with ``footer_html`` last) as ``name``."""
        if self.workers is not None:
            self.workers.wait()
        if footer_html:
            self.body.append(footer_html)
        body = [
            embedded_image(x.path, x.alt) if isinstance(x, _PendingImage) else x for x in self.body
        ]
        self.add_file(name, html_page(self.title, "\n".join(body)))
