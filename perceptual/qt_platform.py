"""Check Qt's platform plugin before Qt aborts the process on it.

When the xcb plugin (``PySide6/Qt/plugins/platforms/libqxcb.so``) cannot be loaded because a
system library is missing, Qt prints a paragraph about "xcb" and aborts (SIGABRT): there is
nothing to catch. :func:`check_platform_plugin` runs ``ldd`` on the plugin first and turns a
missing library into one :class:`~avhead.errors.ConfigError` naming the library and the
``apt-get`` command that installs it (Debian package names follow the soname:
``libxcb-icccm.so.4`` is in ``libxcb-icccm4``).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

from avhead.errors import ConfigError

__all__ = [
    "platform_name",
    "plugin_path",
    "missing_libraries",
    "debian_package",
    "check_platform_plugin",
]

#: sonames whose Debian package does not follow the usual rule
_PACKAGES = {"libGL.so.1": "libgl1", "libEGL.so.1": "libegl1", "libOpenGL.so.0": "libopengl0"}


def platform_name() -> str:
    """The platform plugin Qt will load: ``QT_QPA_PLATFORM``, else wayland or xcb on Linux.

    Returns
    -------
    str
        The plugin's name (``"xcb"``, ``"offscreen"``, ...).
    """
    env = os.environ.get("QT_QPA_PLATFORM", "").strip()
    if env:
        return re.split(r"[:;]", env)[0]
    if os.environ.get("WAYLAND_DISPLAY"):
        return "wayland"
    return "xcb"


def plugin_path(name: str) -> Path | None:
    """``.../PySide6/Qt/plugins/platforms/libq<name>.so`` if it exists.

    Parameters
    ----------
    name : str
        The plugin's name.

    Returns
    -------
    Path or None
        The plugin file, or ``None`` (no PySide6, or no such plugin).
    """
    import importlib.util

    spec = importlib.util.find_spec("PySide6")
    if spec is None or not spec.submodule_search_locations:
        return None
    root = Path(next(iter(spec.submodule_search_locations)))
    path = root / "Qt" / "plugins" / "platforms" / f"libq{name}.so"
    return path if path.is_file() else None


def missing_libraries(ldd_output: str) -> list[str]:
    """The sonames ``ldd`` reports as ``not found``, in order, without duplicates.

    Parameters
    ----------
    ldd_output : str
        What ``ldd FILE`` printed.

    Returns
    -------
    list of str
        E.g. ``["libxcb-icccm.so.4"]``.
    """
    found = re.findall(r"^\s*(\S+)\s*=>\s*not found", ldd_output, flags=re.MULTILINE)
    return list(dict.fromkeys(found))


def debian_package(soname: str) -> str:
    """The Debian package that ships ``soname`` (``libxcb-icccm.so.4`` -> ``libxcb-icccm4``).

    Parameters
    ----------
    soname : str
        A shared library's soname.

    Returns
    -------
    str
        The package name by Debian's naming rule (a few exceptions are listed).
    """
    if soname in _PACKAGES:
        return _PACKAGES[soname]
    m = re.fullmatch(r"(.+?)\.so\.(\d+)(?:\.\d+)*", soname)
    if not m:
        return soname.lower()
    stem, major = m.group(1).lower(), m.group(2)
    return f"{stem}-{major}" if stem[-1].isdigit() else f"{stem}{major}"


def _ldd(path: Path) -> str:
    ldd = shutil.which("ldd")
    if ldd is None:
        return ""
    try:
        done = subprocess.run([ldd, str(path)], capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.SubprocessError):
        return ""
    return done.stdout + done.stderr


def check_platform_plugin(name: str | None = None) -> None:
    """Raise :class:`ConfigError` when Qt's platform plugin ``name`` misses a system library.

    Only Linux is checked (``ldd``); the offscreen and minimal plugins need nothing beyond Qt.

    Parameters
    ----------
    name : str, optional
        The plugin; default :func:`platform_name`.

    Raises
    ------
    ConfigError
        Naming the missing libraries and the ``apt-get`` command that installs them.
    """
    if not sys.platform.startswith("linux"):
        return
    name = name or platform_name()
    if name in ("offscreen", "minimal", "minimalegl"):
        return
    path = plugin_path(name)
    if path is None:
        return
    missing = missing_libraries(_ldd(path))
    if not missing:
        return
    packages = " ".join(dict.fromkeys(debian_package(s) for s in missing))
    raise ConfigError(
        f"Qt's {name} platform plugin ({path.name}) cannot load: missing system "
        f"librar{'y' if len(missing) == 1 else 'ies'} {', '.join(missing)}; install with: "
        f"sudo apt-get install -y {packages}"
    )
