"""Locate the package's shared files (config/, worlds) in any install layout."""
from __future__ import annotations

import sys
from pathlib import Path

PACKAGE = 'ellipse_nav'


def share_dir() -> Path:
    """Return the directory that holds ``config/`` for this installation.

    Looks, in order, in the ament index (a colcon install or a ROS 2
    overlay), next to the source tree (an editable install or a checkout),
    and in ``<prefix>/share/ellipse_nav`` (a plain ``pip install``).

    Returns
    -------
    pathlib.Path
        Directory containing ``config/``.

    Raises
    ------
    FileNotFoundError
        If no candidate holds a ``config`` directory.
    """
    candidates = []
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(Path(get_package_share_directory(PACKAGE)))
    except Exception:  # noqa: BLE001 - not found or ament_index missing
        pass
    candidates.append(Path(__file__).resolve().parent.parent)
    candidates.append(Path(sys.prefix) / 'share' / PACKAGE)
    for candidate in candidates:
        if (candidate / 'config').is_dir():
            return candidate
    searched = ', '.join(str(c) for c in candidates)
    raise FileNotFoundError(f'no config/ directory for {PACKAGE} in: {searched}')


def config_path(*parts: str) -> Path:
    """Return ``share_dir()/config/<parts...>``, e.g. ``config_path('worlds', 'default.yaml')``."""
    return share_dir().joinpath('config', *parts)
