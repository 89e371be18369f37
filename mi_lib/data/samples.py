"""Where the small real samples live: the clip shipped inside the package, and the optional ``shared/`` folder.

* :func:`embedded_clip` - the real RGB-D clip inside the package (``mi_lib/samples/<name>``; today the 16 TUM
  RGB-D fr1/xyz frames at 320x240, CC BY 4.0). Always present: notebooks and the real-clip config use it, so they
  give the same outputs on every clone.
* :func:`shared_root`, :func:`real_sample` - the larger samples in ``shared/data/real`` beside the repository
  (development and CI only; absent on a user's clone). Tests that need them skip when these return None.

The environment variable ``MI_LIB_SHARED`` overrides where the shared folder is: a path, or ``none`` to hide it
(the newcomer check, ``make test-newcomer``, runs the notebooks so, as a user's clone sees them).

A config's ``data.root`` may name the embedded clip as ``embedded:<name>`` (:func:`resolve_root`).
"""
from __future__ import annotations

import os
from pathlib import Path

__all__ = ["SHARED_ENV", "EMBEDDED_CLIPS", "EMBEDDED_PREFIX", "embedded_clip", "shared_root", "real_sample",
           "resolve_root"]

SHARED_ENV = "MI_LIB_SHARED"
EMBEDDED_PREFIX = "embedded:"
_PACKAGE = Path(__file__).resolve().parents[1]  # mi_lib/
#: clips shipped in mi_lib/samples/, with what they hold
EMBEDDED_CLIPS = {"tum_fr1_xyz": "TUM RGB-D freiburg1_xyz, 16 frames at 320x240, Kinect depth + mocap poses"}


def embedded_clip(name: str = "tum_fr1_xyz") -> Path:
    """Path of the clip ``name`` shipped inside the package (a TUM sequence folder for ``tum_fr1_xyz``)."""
    if name not in EMBEDDED_CLIPS:
        raise ValueError(f"unknown embedded clip {name!r}; expected one of {', '.join(EMBEDDED_CLIPS)}")
    path = _PACKAGE / "samples" / name
    if not (path / "rgb.txt").is_file():
        raise FileNotFoundError(f"the embedded clip {path} is missing (reinstall mi_lib, or run "
                                f"python data_scripts/make_embedded_clip.py)")
    return path


def shared_root() -> Path | None:
    """The ``shared/`` folder beside the repository, or ``$MI_LIB_SHARED``; None when absent or hidden
    (``MI_LIB_SHARED=none``)."""
    env = os.environ.get(SHARED_ENV)
    if env is not None:
        if env.strip().lower() in ("", "none", "0", "off"):
            return None
        path = Path(env).expanduser().resolve()
    else:
        path = _PACKAGE.parent.parent / "shared"
    return path if path.is_dir() else None


def real_sample(name: str) -> Path | None:
    """``shared/data/real/<name>`` when present (and not hidden), else None."""
    root = shared_root()
    if root is None:
        return None
    path = root / "data" / "real" / name
    return path if path.is_dir() else None


def resolve_root(root):
    """``embedded:<name>`` -> the embedded clip's path (str); anything else unchanged."""
    if isinstance(root, str) and root.startswith(EMBEDDED_PREFIX):
        return str(embedded_clip(root[len(EMBEDDED_PREFIX):]))
    return root
