"""Where glaam finds the CANDIDE-3 model file.

The file is not distributed with glaam: its author, Jörgen Ahlberg (Image
Coding Group, Linköping University), publishes it on his CANDIDE page.
"""

from __future__ import annotations

import os
from pathlib import Path

from glaam.candide.model import DEFAULT_ACTION_UNITS, CandideModel
from glaam.errors import ModelNotFoundError
from glaam.io.paths import shared_dir, user_dir

ENV_VAR = "GLAAM_CANDIDE"


def candidate_paths(explicit: str | os.PathLike | None = None) -> list[Path]:
    """Places searched, in order: ``--candide``, ``$GLAAM_CANDIDE``, ``candide3.wfm`` in the
    user data folder (:func:`glaam.io.paths.user_dir`), ``assets/candide3.wfm`` of the shared
    data (:func:`glaam.io.paths.shared_dir`)."""
    paths = []
    if explicit:
        paths.append(Path(explicit))
    if os.environ.get(ENV_VAR):
        paths.append(Path(os.environ[ENV_VAR]))
    paths.append(user_dir() / "candide3.wfm")
    paths.append(shared_dir() / "assets" / "candide3.wfm")
    return paths


def find_model_file(explicit: str | os.PathLike | None = None) -> Path:
    """The first existing model file; an explicit path must exist itself."""
    if explicit and Path(explicit).is_dir():
        raise ModelNotFoundError(f"CANDIDE-3 model file {explicit} is a folder; give the .wfm file in it")
    if explicit and not Path(explicit).is_file():
        raise ModelNotFoundError(f"CANDIDE-3 model file not found: {explicit}")
    for path in candidate_paths(explicit):
        if path.is_file():
            return path
    tried = ", ".join(str(p) for p in candidate_paths(explicit))
    raise ModelNotFoundError(
        "no CANDIDE-3 model file (candide3.wfm) found; tried " + tried + ". "
        "Download CANDIDE-3 from its author's CANDIDE page (Jörgen Ahlberg, "
        "Linköping University) and pass --candide PATH, set $GLAAM_CANDIDE, "
        f"or put it at {user_dir() / 'candide3.wfm'}."
    )


def load_default_model(explicit=None, action_units=None):
    """:class:`~glaam.candide.model.CandideModel` from the located file."""
    return CandideModel.from_file(find_model_file(explicit), action_units or DEFAULT_ACTION_UNITS)
