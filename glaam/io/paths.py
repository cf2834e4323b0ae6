"""Where glaam finds its own files, the user's files, and the shared data.

- **Package files** (shaders, the skin-colour model, the default synthetic
  face's adaptation) ship inside the package, as ``glaam/shaders/`` and
  ``glaam/assets/``, and are found the same way in a checkout and in an
  installed wheel.
- **User data** (the generic models that ``glaam track`` uses without
  ``--model``, the CANDIDE-3 file if you keep it there) lives in one folder:
  ``$GLAAM_HOME`` if set, else ``$XDG_DATA_HOME/glaam``, else
  ``~/.local/share/glaam``.
- **Shared data** (the clips and faces of ``../shared``): ``$GLAAM_SHARED``
  if set, else ``shared/`` beside the checkout holding this package, else
  ``../shared`` from the working folder.
"""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parents[1]
#: The checkout holding the package (``pyproject.toml`` beside it), or None for an installed wheel.
CHECKOUT_DIR = PACKAGE_DIR.parent if (PACKAGE_DIR.parent / "pyproject.toml").is_file() else None


def package_file(*parts: str) -> Path:
    """A file shipped inside the package, e.g. ``package_file("assets", "skin_model.json")``."""
    return PACKAGE_DIR.joinpath(*parts)


def user_dir() -> Path:
    """The user data folder: ``$GLAAM_HOME``, ``$XDG_DATA_HOME/glaam`` or ``~/.local/share/glaam``.

    >>> import os
    >>> os.environ["GLAAM_HOME"] = "/tmp/glaam-home"; str(user_dir())
    '/tmp/glaam-home'
    >>> del os.environ["GLAAM_HOME"]
    """
    if os.environ.get("GLAAM_HOME"):
        return Path(os.environ["GLAAM_HOME"])
    base = os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share"
    return Path(base) / "glaam"


def shared_dir() -> Path:
    """The shared data folder (may not exist): ``$GLAAM_SHARED``, the checkout's ``../shared``, or ``./../shared``."""
    if os.environ.get("GLAAM_SHARED"):
        return Path(os.environ["GLAAM_SHARED"])
    if CHECKOUT_DIR is not None and (CHECKOUT_DIR.parent / "shared").is_dir():
        return CHECKOUT_DIR.parent / "shared"
    return Path.cwd().parent / "shared"
