"""Person models trained on a synthetic sequence itself, its truth as the labels."""

from __future__ import annotations

from tqdm import tqdm

from glaam.activemodel import ActiveModel
from glaam.candide.model import CandideModel
from glaam.training.faces import collect_faces
from glaam.training.trainer import train_active_model
from glaam.warp import NormalisedLayout, WarpBackend, make_backend

TRAIN_STRIDE = 3


def train_on_sequence(model: CandideModel, seq_dir, modes=("rgb", "gray"), stride: int = TRAIN_STRIDE,
                        backend: str | WarpBackend = "cpu", components=0.95, sources=None,
                        progress: bool = False) -> dict[str, ActiveModel]:
    """Person-specific models trained on a synthetic sequence itself (every ``stride``-th
    frame, or the given ``sources``), no mirroring, the truth's action-unit range recorded
    (:func:`~glaam.training.trainer.train_active_model`'s ``record_range``); one per mode.

    ``backend``: a backend name (one is opened for the training and closed after it) or an
    open :class:`~glaam.warp.WarpBackend` of ``model``'s layout, left open.  Each model's
    ``training`` holds its report (faces used, components, seconds, backend)."""
    if sources is None:
        sources = collect_faces(model, [seq_dir], stride=stride).sources
    owned = not isinstance(backend, WarpBackend)
    warp = make_backend(backend, NormalisedLayout(model)) if owned else backend
    out = {}
    try:
        for mode in modes:
            bar = None
            if progress:
                bar = tqdm(total=len(sources), unit="face", desc=f"train {mode}", disable=None)
            try:
                out[mode], _ = train_active_model(model, sources, mode, warp, components, mirror=False,
                                                  progress=bar.update if bar else None, record_range=True)
            finally:
                if bar:
                    bar.close()
    finally:
        if owned:
            warp.close()
    return out
