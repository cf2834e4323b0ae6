"""An adaptation: the CANDIDE-3 model fitted to one face in one image.

Stored as JSON (``*.adaptation.json``)::

    {"format": "glaam-adaptation", "version": 1,
     "image": "relative/or/absolute/path.jpg", "image_size": [w, h],
     "pose": {"rx": ..., "ry": ..., "rz": ..., "tx": ..., "ty": ..., "scale": ...},
     "action_units": {"jaw_drop": ..., ...},
     "shape_units": {"head_height": ..., ...},
     "fit": {...}}

Convention: pose and action units as in :mod:`glaam.candide.pose` (radians,
frame pixels of the image, pixels per model unit); shape units by the keys of
:meth:`glaam.candide.model.CandideModel.shape_unit_keys`, missing ones 0.
A relative ``image`` path is relative to the JSON file's folder.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from glaam.candide.model import CandideModel
from glaam.candide.pose import POSE_KEYS
from glaam.errors import GlaamError
from glaam.io.atomic import atomic_write_text

FORMAT = "glaam-adaptation"
VERSION = 1


@dataclass
class Adaptation:
    """Model parameters for one face; see the module docstring for units."""

    image: str
    pose: dict[str, float]
    action_units: dict[str, float] = field(default_factory=dict)
    shape_units: dict[str, float] = field(default_factory=dict)
    image_size: tuple[int, int] | None = None
    fit: dict = field(default_factory=dict)
    source: Path | None = None

    def params(self, model: CandideModel) -> np.ndarray:
        """The absolute parameter vector ``p`` (6 + k,) for ``model``'s AUs."""
        pose = [float(self.pose.get(k, 0.0)) for k in POSE_KEYS]
        aus = [float(self.action_units.get(k, 0.0)) for k in model.action_unit_keys]
        return np.array(pose + aus)

    def shape_levels(self, model: CandideModel) -> np.ndarray:
        """Shape-unit levels ``(n_shape_units,)`` in the model's order."""
        unknown = set(self.shape_units) - set(model.shape_unit_keys)
        if unknown:
            raise GlaamError(f"{self.source}: unknown shape units {sorted(unknown)}")
        return np.array([float(self.shape_units.get(k, 0.0)) for k in model.shape_unit_keys])

    def image_path(self) -> Path:
        p = Path(self.image)
        if not p.is_absolute() and self.source is not None:
            p = self.source.parent / p
        return p

    @classmethod
    def from_params(cls, model: CandideModel, image, p, shape_levels=None, **kw) -> "Adaptation":
        p = np.asarray(p, float)
        su = np.zeros(model.n_shape_units) if shape_levels is None else np.asarray(shape_levels)
        return cls(
            image=str(image),
            pose={k: float(v) for k, v in zip(POSE_KEYS, p[:6])},
            action_units={k: float(v) for k, v in zip(model.action_unit_keys, p[6:])},
            shape_units={k: float(v) for k, v in zip(model.shape_unit_keys, su) if v != 0.0},
            **kw,
        )

    def to_json(self) -> dict:
        d = {"format": FORMAT, "version": VERSION, "image": self.image}
        if self.image_size is not None:
            d["image_size"] = list(self.image_size)
        d.update(pose=self.pose, action_units=self.action_units, shape_units=self.shape_units)
        if self.fit:
            d["fit"] = self.fit
        return d

    def save(self, path: str | os.PathLike) -> None:
        atomic_write_text(path, json.dumps(self.to_json(), indent=2) + "\n")


def load_adaptation(path: str | os.PathLike) -> Adaptation:
    """Read an adaptation file; a malformed one raises :class:`GlaamError`."""
    path = Path(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise GlaamError(f"cannot read adaptation {path}: {exc.strerror}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise GlaamError(f"{path}: not a JSON adaptation file ({exc})") from None
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise GlaamError(f"{path}: not a glaam adaptation file (format != {FORMAT!r})")
    if d.get("version") != VERSION:
        raise GlaamError(f"{path}: adaptation version {d.get('version')!r}, this glaam reads {VERSION}")
    try:
        pose = {k: float(d["pose"][k]) for k in POSE_KEYS}
        aus = {str(k): float(v) for k, v in d.get("action_units", {}).items()}
        sus = {str(k): float(v) for k, v in d.get("shape_units", {}).items()}
        size = tuple(int(v) for v in d["image_size"]) if "image_size" in d else None
        image = str(d["image"])
    except (KeyError, TypeError, ValueError) as exc:
        raise GlaamError(f"{path}: malformed adaptation ({exc!r})") from None
    if not (np.isfinite(list(pose.values())).all() and pose["scale"] > 0):
        raise GlaamError(f"{path}: pose must be finite with scale > 0")
    return Adaptation(image=image, pose=pose, action_units=aus, shape_units=sus,
                      image_size=size, fit=d.get("fit", {}), source=path)
