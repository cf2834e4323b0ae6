"""The default synthetic sequence: the astronaut photo, adapted, under the default motion."""

from __future__ import annotations

from pathlib import Path

from tqdm import tqdm

from glaam.candide.adaptation import load_adaptation
from glaam.candide.model import CandideModel
from glaam.errors import GlaamError
from glaam.synth.sequence import (
    DEFAULT_ADAPTATION,
    adaptation_image_spec,
    load_face_image,
    resolve_backend,
    synthesize,
    write_sequence,
)

DEFAULT_FRAMES = 300
DEFAULT_SIZE = (640, 480)


def synthesize_astronaut(out_dir, model: CandideModel, n_frames: int = DEFAULT_FRAMES,
                         size=DEFAULT_SIZE, seed: int = 0, progress: bool = False) -> Path:
    """Write the default synthetic sequence (astronaut, default motion) into ``out_dir``.

    The same as ``glaam synth --out OUT_DIR --frames N --size WxH --seed S``.
    """
    path = DEFAULT_ADAPTATION
    if not path.is_file():
        raise GlaamError(f"default adaptation {path} is missing (the synthetic benchmark video needs it)")
    adaptation = load_adaptation(path)
    spec = adaptation_image_spec(adaptation)
    face = load_face_image(spec)
    backend = resolve_backend("auto")
    frames = synthesize(model, face, adaptation, n_frames, tuple(size), seed, backend=backend)
    if progress:
        frames = tqdm(frames, total=n_frames, unit="frame", desc="synth", disable=None)
    out_dir = Path(out_dir)
    write_sequence(out_dir, frames, model, adaptation.shape_levels(model), tuple(size),
                   meta={"seed": seed, "noise": 0.0, "lighting": False, "backend": backend,
                         "face": spec, "adaptation": str(path)})
    return out_dir
