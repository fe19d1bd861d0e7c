"""Writing tables as Markdown, LaTeX, CSV and HTML (small, dependency-free formatters).

A table is a :class:`pandas.DataFrame` whose index is the first column; numbers are written
with a fixed number of decimals (the paper prints 4).
"""

from __future__ import annotations

import html
import math
from collections.abc import Callable, Mapping

import pandas as pd

__all__ = ["Formatter", "to_markdown", "to_latex", "to_html", "to_csv", "format_number"]

Formatter = Callable[[object], str]


def format_number(value: object, decimals: int = 4) -> str:
    """``0.74074`` -> ``"0.7407"``; NaN/None -> ``"–"``; integers stay integers; text unchanged.

    Parameters
    ----------
    value : object
        A number, bool, None or anything else.
    decimals : int, optional
        Decimals of a float (default 4); with 0, integral floats print as integers.

    Returns
    -------
    str
        The text (bools as ``yes``/``no``, infinities as ``∞``/``−∞``).
    """
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "–"
        if math.isinf(value):
            return "∞" if value > 0 else "−∞"
        if value.is_integer() and abs(value) < 1e15 and decimals == 0:
            return str(int(value))
        return f"{value:.{decimals}f}"
    try:
        f = float(value)  # numpy scalars
    except (TypeError, ValueError):
        return str(value)
    if hasattr(value, "dtype") and getattr(value.dtype, "kind", "") in "iu":
        return str(int(f))
    return format_number(f, decimals)


def _cells(
    table: pd.DataFrame, decimals: int | Mapping[str, int], formatters: Mapping[str, Formatter]
) -> tuple[list[str], list[list[str]]]:
    def fmt(column: str, value: object) -> str:
        if column in formatters:
            return formatters[column](value)
        d = decimals.get(column, 4) if isinstance(decimals, Mapping) else decimals
        return format_number(value, d)

    index_name = str(table.index.name or "")
    header = [index_name, *map(str, table.columns)]
    rows = []
    for key, row in table.iterrows():
        rows.append([fmt(index_name, key), *(fmt(str(c), row[c]) for c in table.columns)])
    return header, rows


def to_markdown(
    table: pd.DataFrame,
    *,
    decimals: int | Mapping[str, int] = 4,
    formatters: Mapping[str, Formatter] | None = None,
    headers: Mapping[str, str] | None = None,
) -> str:
    """GitHub-flavoured Markdown; numbers right-aligned.

    Parameters
    ----------
    table : pandas.DataFrame
        The table; its index is the first column.
    decimals : int or Mapping[str, int], optional
        Decimals of numbers, for all columns or per column name (default 4).
    formatters : Mapping[str, Formatter] or None, optional
        Column name -> function formatting its values (overrides ``decimals``).
    headers : Mapping[str, str] or None, optional
        Column name -> header text shown instead.

    Returns
    -------
    str
        The Markdown table, ending in a newline.
    """
    header, rows = _cells(table, decimals, formatters or {})
    header = [(headers or {}).get(h, h) for h in header]
    widths = [
        max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)
    ]
    lines = ["| " + " | ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)) + " |"]
    lines.append(
        "|"
        + "|".join([":" + "-" * (widths[0] + 1), *("-" * (w + 1) + ":" for w in widths[1:])])
        + "|"
    )
    for r in rows:
        cells = [
            r[0].ljust(widths[0]),
            *(c.rjust(w) for c, w in zip(r[1:], widths[1:], strict=True)),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


_LATEX_SPECIAL = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
    "–": "--",
    "−": "$-$",
    "∞": r"$\infty$",
}


def latex_escape(text: str) -> str:
    return "".join(_LATEX_SPECIAL.get(ch, ch) for ch in text)


def to_latex(
    table: pd.DataFrame,
    *,
    decimals: int | Mapping[str, int] = 4,
    formatters: Mapping[str, Formatter] | None = None,
    headers: Mapping[str, str] | None = None,
    caption: str | None = None,
    label: str | None = None,
) -> str:
    """A ``table`` environment with a booktabs ``tabular`` (``headers`` may hold raw LaTeX).

    Parameters
    ----------
    table : pandas.DataFrame
        The table; its index is the first column.
    decimals : int or Mapping[str, int], optional
        Decimals of numbers, for all columns or per column name (default 4).
    formatters : Mapping[str, Formatter] or None, optional
        Column name -> function formatting its values (overrides ``decimals``).
    headers : Mapping[str, str] or None, optional
        Column name -> header text shown instead.
    caption : str or None, optional
        Caption (escaped).
    label : str or None, optional
        LaTeX ``\\label`` key.

    Returns
    -------
    str
        The LaTeX source, ending in a newline.
    """
    header, rows = _cells(table, decimals, formatters or {})
    header = [(headers or {}).get(h, latex_escape(h)) for h in header]
    spec = "l" + "r" * (len(header) - 1)
    lines = [r"\begin{table}[t]", r"\centering"]
    if caption:
        lines.append(rf"\caption{{{latex_escape(caption)}}}")
    if label:
        lines.append(rf"\label{{{label}}}")
    lines += [
        rf"\begin{{tabular}}{{{spec}}}",
        r"\toprule",
        " & ".join(header) + r" \\",
        r"\midrule",
    ]
    for r in rows:
        lines.append(" & ".join(latex_escape(c) for c in r) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    return "\n".join(lines) + "\n"


def to_html(
    table: pd.DataFrame,
    *,
    decimals: int | Mapping[str, int] = 4,
    formatters: Mapping[str, Formatter] | None = None,
    headers: Mapping[str, str] | None = None,
    caption: str | None = None,
    css_class: str = "avhead",
) -> str:
    """An HTML ``<table>`` fragment (``headers`` may hold raw HTML, e.g. ``C<sub>A</sub>``).

    Parameters
    ----------
    table : pandas.DataFrame
        The table; its index is the first column.
    decimals : int or Mapping[str, int], optional
        Decimals of numbers, for all columns or per column name (default 4).
    formatters : Mapping[str, Formatter] or None, optional
        Column name -> function formatting its values (overrides ``decimals``).
    headers : Mapping[str, str] or None, optional
        Column name -> header text shown instead.
    caption : str or None, optional
        Caption (escaped).
    css_class : str, optional
        Class of the ``<table>`` (default ``"avhead"``).

    Returns
    -------
    str
        The HTML fragment, ending in a newline.
    """
    header, rows = _cells(table, decimals, formatters or {})
    header = [(headers or {}).get(h, html.escape(h)) for h in header]
    out = [f'<table class="{css_class}">']
    if caption:
        out.append(f"<caption>{html.escape(caption)}</caption>")
    out.append("<thead><tr>" + "".join(f"<th>{h}</th>" for h in header) + "</tr></thead>")
    out.append("<tbody>")
    for r in rows:
        out.append(
            "<tr>"
            + f"<th>{html.escape(r[0])}</th>"
            + "".join(f"<td>{html.escape(c)}</td>" for c in r[1:])
            + "</tr>"
        )
    out.append("</tbody></table>")
    return "\n".join(out) + "\n"


def to_csv(table: pd.DataFrame) -> str:
    """CSV with full precision (``repr`` of floats), index as the first column.

    Parameters
    ----------
    table : pandas.DataFrame
        The table.

    Returns
    -------
    str
        The CSV text, ``\\n`` line ends.
    """
    return table.to_csv(float_format=None, lineterminator="\n")
