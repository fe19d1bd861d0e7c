"""The protocol templates that ship with avhead (``perceptual/protocols/``).

A lab starts a study from one of them (``avhead protocol new terissi2011 -o study/test.toml``)
and edits its ``[tokens]`` and ``[model]`` paths; the templates are package data, so this works
from an installed wheel as from a checkout (where ``protocols/`` links to the same folder).
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

from avhead._atomic import atomic_write_text
from avhead.errors import ConfigError

__all__ = ["templates_dir", "template_names", "template_path", "write_template"]


def templates_dir() -> Path:
    """The folder of the packaged templates (protocols and the files they come with).

    Returns
    -------
    pathlib.Path
        ``perceptual/protocols`` of the installed package.
    """
    return Path(str(resources.files("perceptual") / "protocols"))


def template_names() -> tuple[str, ...]:
    """Names of the protocol templates (file names without ``.toml``), sorted.

    Returns
    -------
    tuple of str
        The template names.
    """
    return tuple(sorted(p.stem for p in templates_dir().glob("*.toml")))


def template_path(name: str) -> Path:
    """The template file of ``name``; a :class:`ConfigError` names the known ones.

    Parameters
    ----------
    name : str
        A template name (one of :func:`template_names`).

    Returns
    -------
    pathlib.Path
        The template's ``.toml`` file.

    Raises
    ------
    ConfigError
        If ``name`` is not a template.
    """
    names = template_names()
    if name not in names:
        raise ConfigError(f"unknown protocol template {name!r}: expected one of {', '.join(names)}")
    return templates_dir() / f"{name}.toml"


def write_template(name: str, output: str | os.PathLike, *, force: bool = False) -> Path:
    """Copy template ``name`` to ``output`` (atomically); refuses to overwrite unless ``force``.

    Paths inside the protocol are relative to the file, so they now point next to ``output``:
    edit ``[tokens] path`` and ``[model] path`` (``avhead protocol check`` lists what is missing).

    Parameters
    ----------
    name : str
        A template name (one of :func:`template_names`).
    output : str or os.PathLike
        The protocol file to write; must end in ``.toml``. Missing parent folders are made.
    force : bool, optional
        Overwrite ``output`` if it exists (default False).

    Returns
    -------
    pathlib.Path
        The file written.

    Raises
    ------
    ConfigError
        If ``name`` is unknown, or ``output`` is a folder, exists (without ``force``), does not
        end in ``.toml`` or has a parent that is not a folder.
    """
    source = template_path(name)
    out = Path(output)
    if out.is_dir():
        raise ConfigError(f"output {out} is a folder: expected a protocol file name (.toml)")
    if out.exists() and not force:
        raise ConfigError(f"{out} exists: give another name, or --force to overwrite it")
    if out.suffix != ".toml":
        raise ConfigError(f"output {out}: expected a file name ending in .toml")
    if out.parent.exists() and not out.parent.is_dir():
        raise ConfigError(f"cannot write {out}: {out.parent} is not a folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, source.read_text(encoding="utf-8"))
    return out
