"""``glaam synth``: write a synthetic face video with its ground truth.

The adapted face photo is rendered on the CANDIDE-3 model under the default
motion of :mod:`glaam.synth.motion` (seeded, so the same command always
writes the same video) over a textured background.  Output files are those
of :mod:`glaam.synth.sequence`: ``video.avi``, ``truth.csv``,
``truth_landmarks.csv`` and ``sequence.json``.

Defaults: the astronaut (``skimage.data.astronaut()``) with
``assets/astronaut.adaptation.json``.  Given only ``--adaptation``, the face
is the image that adaptation names; ``--face`` alone is refused unless it is
the astronaut, since an adaptation belongs to one image.
"""

from __future__ import annotations

import time
from pathlib import Path

from glaam.commands.argtypes import frame_size, non_negative_float, positive_int
from glaam.errors import GlaamError
from glaam.synth.sequence import DEFAULT_ADAPTATION

ASTRONAUT = "skimage:astronaut"


def add_parser(subparsers):
    p = subparsers.add_parser(
        "synth", help="render a synthetic face video with ground-truth pose, AUs and landmarks",
        description="Render the adapted face photo on the CANDIDE-3 model under a seeded, smooth "
                    "head motion with each action unit in turn, and write video.avi, truth.csv, "
                    "truth_landmarks.csv and sequence.json into --out.")
    p.add_argument("--face", metavar="IMAGE",
                   help="face photo (file, or skimage:NAME); default: the adaptation's image")
    p.add_argument("--adaptation", metavar="FILE",
                   help="adaptation of the model to that photo; default: the astronaut's, shipped with glaam")
    p.add_argument("--out", metavar="DIR", required=True, help="output folder (created)")
    p.add_argument("--frames", type=positive_int, default=300, metavar="N", help="frames (default 300)")
    p.add_argument("--seed", type=int, default=0, help="motion, background and noise seed (default 0)")
    p.add_argument("--size", type=frame_size, default=(640, 480), metavar="WxH",
                   help="frame size (default 640x480)")
    p.add_argument("--noise", type=non_negative_float, default=0.0, metavar="SIGMA",
                   help="Gaussian pixel noise, standard deviation in grey levels (default 0)")
    p.add_argument("--lighting", action="store_true",
                   help="slow gain/offset ramp on the face (gain 1 -> 0.75, offset 0 -> +20)")
    p.add_argument("--backend", choices=("auto", "gl", "cpu"), default="auto",
                   help="renderer (default auto: GL when a context can be made)")
    p.add_argument("--candide", metavar="PATH", help="CANDIDE-3 model file")
    p.set_defaults(func=run)


def _inputs(args):
    """(face spec, adaptation) from the arguments and their defaults."""
    from glaam.candide.adaptation import load_adaptation
    from glaam.synth.sequence import adaptation_image_spec

    if args.adaptation is None:
        if args.face is not None and args.face != ASTRONAUT:
            raise GlaamError("--face needs --adaptation (the model fitted to that image); "
                             "the default adaptation belongs to the astronaut")
        if not DEFAULT_ADAPTATION.is_file():
            raise GlaamError(f"default adaptation {DEFAULT_ADAPTATION} is missing; pass --adaptation")
        path = DEFAULT_ADAPTATION
    else:
        path = Path(args.adaptation)
        if not path.is_file():
            raise GlaamError(f"adaptation file not found: {path}")
    adaptation = load_adaptation(path)
    return args.face or adaptation_image_spec(adaptation), adaptation, path


def run(args) -> int:
    from tqdm import tqdm

    from glaam.candide.locate import load_default_model
    from glaam.synth.sequence import load_face_image, resolve_backend, synthesize, write_sequence

    face_spec, adaptation, adaptation_path = _inputs(args)
    face = load_face_image(face_spec)
    model = load_default_model(getattr(args, "candide", None))
    backend = resolve_backend(args.backend)
    frames = synthesize(model, face, adaptation, args.frames, args.size, args.seed,
                        noise=args.noise, lighting=args.lighting, backend=backend)
    meta = {"seed": args.seed, "noise": args.noise, "lighting": args.lighting,
            "backend": backend, "face": str(face_spec), "adaptation": str(adaptation_path)}
    start = time.perf_counter()
    progress = tqdm(frames, total=args.frames, unit="frame", desc="synth", disable=None)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise GlaamError(f"--out {out} exists and is not a folder")
    try:
        info = write_sequence(out, progress, model, adaptation.shape_levels(model), args.size, meta=meta)
    except OSError as exc:
        raise GlaamError(f"cannot write the sequence to {out}: {exc.strerror or exc}") from None
    elapsed = time.perf_counter() - start
    print(f"wrote {info['frames']} frames {args.size[0]}x{args.size[1]} to {args.out} "
          f"(codec {info['codec']}{', lossless' if info['lossless'] else ''}, {backend} renderer; "
          f"{1e3 * elapsed / max(info['frames'], 1):.1f} ms/frame)")
    return 0
