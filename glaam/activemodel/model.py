"""A trained active model: texture model, update matrix, and what made them.

Stored as one ``.npz`` read with ``allow_pickle=False``: arrays for the mean,
eigentextures, ``U`` and ``G``, and every other field as JSON text in the
``meta`` entry, so a model file from someone else cannot run code.

Convention: ``update`` ``U`` is ``(P, D)`` mapping a residual ``(D,)`` to the
local update ``dp`` of :func:`glaam.candide.pose.compose`; ``gradient``
``G`` is ``(D, P)``; ``shape_levels`` ``(n_shape_units,)`` is the person's
head shape used when none is given (mean of the training faces).
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from glaam.activemodel.protocol import PerturbationProtocol
from glaam.errors import GlaamError
from glaam.io.atomic import atomic_path
from glaam.io.paths import user_dir
from glaam.texture.model import TextureModel

FORMAT = "glaam-active-model"
VERSION = 1
_ARRAYS = ("mean", "components", "variances", "update", "gradient", "shape_levels")


@dataclass
class ActiveModel:
    texture: TextureModel
    update: np.ndarray
    gradient: np.ndarray
    param_names: tuple[str, ...]
    action_units: tuple[str, ...]
    shape_levels: np.ndarray
    layout_size: tuple[int, int] = (40, 42)
    protocol: PerturbationProtocol = field(default_factory=PerturbationProtocol)
    training: dict = field(default_factory=dict)

    @property
    def mode(self) -> str:
        return self.texture.mode

    @property
    def is_person_model(self) -> bool:
        """Whether this model was trained on one person's face: a person model, used as it is.

        Models trained on faces of many people (mirrored copies added) are
        generic: ``glaam track`` first learns a person model from the video
        with them.  The trainer records which (``training["person"]``); for
        files without the record, a bootstrapped or unmirrored model is a
        person model.
        """
        t = self.training
        if "person" in t:
            return bool(t["person"])
        return "bootstrap" in t or t.get("mirrored") is False

    @property
    def n_params(self) -> int:
        return len(self.param_names)

    def require_action_units(self, model, name: str = "the active model") -> None:
        """Raise :class:`GlaamError` unless this model was trained for ``model``'s action units
        (a :class:`~glaam.candide.model.CandideModel`); ``name`` names it in the message."""
        if tuple(model.action_unit_keys) != tuple(self.action_units):
            raise GlaamError(f"{name} was trained for action units {self.action_units}, "
                             f"the CANDIDE model has {model.action_unit_keys}")

    def require_layout(self, layout, name: str = "the active model") -> None:
        """Raise :class:`GlaamError` unless the texture fits ``layout`` (a
        :class:`~glaam.warp.layout.NormalisedLayout`) in this model's mode; ``name``
        names the model in the message."""
        channels = 3 if self.mode == "rgb" else 1
        if self.texture.dim != layout.n_pixels * channels:
            raise GlaamError(f"{name}: its textures hold {self.texture.dim} values, but a {self.mode} model "
                             f"for this CANDIDE-3 file has {layout.n_pixels} pixels x {channels} channel(s) = "
                             f"{layout.n_pixels * channels} (a model of another mode or CANDIDE file?)")

    def meta(self) -> dict:
        return {
            "format": FORMAT,
            "version": VERSION,
            "mode": self.mode,
            "param_names": list(self.param_names),
            "action_units": list(self.action_units),
            "layout_size": list(self.layout_size),
            "protocol": self.protocol.to_json(),
            "total_variance": self.texture.total_variance,
            "training": self.training,
        }

    def save(self, path: str | os.PathLike) -> None:
        arrays = {
            "mean": self.texture.mean,
            "components": self.texture.components,
            "variances": self.texture.variances,
            "update": self.update.astype(np.float32),
            "gradient": self.gradient.astype(np.float32),
            "shape_levels": np.asarray(self.shape_levels, np.float64),
            "meta": np.array(json.dumps(self.meta())),
        }
        with atomic_path(path, suffix=".npz") as tmp:
            np.savez(tmp, **arrays)


def models_dir() -> Path:
    """Where ``make demo`` (``glaam demo``) puts the generic models: ``models/`` in the user data
    folder (:func:`glaam.io.paths.user_dir`)."""
    return user_dir() / "models"


def default_model_path(mode: str) -> Path:
    """The model ``glaam track`` uses without ``--model``: ``$GLAAM_MODEL``, else
    ``generic-<mode>.npz`` in :func:`models_dir`."""
    env = os.environ.get("GLAAM_MODEL")
    return Path(env) if env else models_dir() / f"generic-{mode}.npz"


def load_active_model(path: str | os.PathLike) -> ActiveModel:
    """Read a model file; a wrong, truncated or future-version file raises :class:`GlaamError`.

    So does a model whose arrays hold NaN or infinite values (it would
    track nothing), and one whose texture does not fit its mode.
    """
    path = Path(path)
    if path.is_dir():
        raise GlaamError(f"{path}: a folder, not a model file")
    if not path.is_file():
        raise GlaamError(f"model file not found: {path}")
    with open(path, "rb") as f:
        zip_magic = f.read(4) == b"PK\x03\x04"
    if not zip_magic:  # NumPy would read it as a pickle, and advise allow_pickle
        raise GlaamError(f"{path}: not a glaam model file (not an .npz archive)")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in (*_ARRAYS, "meta") if k not in z.files]
            if missing:
                raise GlaamError(f"{path}: not a glaam model file (missing {', '.join(missing)})")
            arrays = {k: z[k] for k in _ARRAYS}
            meta = json.loads(str(z["meta"]))
    except GlaamError:
        raise
    except ValueError as exc:
        if "pickle" in str(exc):  # an object array: nothing glaam writes
            raise GlaamError(f"{path}: not a glaam model file (it holds Python objects, not arrays)") from None
        raise GlaamError(f"{path}: unreadable or truncated model file ({exc.__class__.__name__}: {exc})") from None
    except (OSError, zipfile.BadZipFile, EOFError, KeyError) as exc:
        raise GlaamError(f"{path}: unreadable or truncated model file ({exc.__class__.__name__}: {exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise GlaamError(f"{path}: not a glaam model file")
    if meta.get("version") != VERSION:
        raise GlaamError(f"{path}: model format version {meta.get('version')!r}; this glaam reads {VERSION} "
                         "(retrain with this version, or upgrade glaam)")
    try:
        texture = TextureModel(meta["mode"], arrays["mean"], arrays["components"], arrays["variances"],
                               float(meta["total_variance"]))
        model = ActiveModel(
            texture=texture,
            update=arrays["update"],
            gradient=arrays["gradient"],
            param_names=tuple(meta["param_names"]),
            action_units=tuple(meta["action_units"]),
            shape_levels=arrays["shape_levels"],
            layout_size=tuple(meta["layout_size"]),
            protocol=PerturbationProtocol(**meta["protocol"]),
            training=meta.get("training", {}),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise GlaamError(f"{path}: malformed model metadata ({' '.join(str(exc).split()) or type(exc).__name__})") from None
    for name, a in arrays.items():
        if not np.issubdtype(a.dtype, np.number) or not np.all(np.isfinite(a)):
            what = "not numbers" if not np.issubdtype(a.dtype, np.number) else "NaN or infinite values"
            raise GlaamError(f"{path}: corrupt model file ({name!r} holds {what})")
    D, P = texture.dim, model.n_params
    if model.update.shape != (P, D) or model.gradient.shape != (D, P) or texture.components.shape[0] != D:
        raise GlaamError(f"{path}: inconsistent array shapes (U {model.update.shape}, G {model.gradient.shape}, "
                         f"D {D}, P {P})")
    return model
