"""``glaam track``: head pose and action units for every frame of a video."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from glaam.activemodel import default_model_path
from glaam.errors import GlaamError

#: Frames ``--adapt`` bootstraps on by default: a minute at 25 fps.  The
#: bootstrap tracks them 12 times (3 rounds, 9 mouth placements), so an
#: hour-long video would otherwise take 12 times its tracking time to adapt.
ADAPT_FRAMES = 1500


def add_parser(subparsers):
    p = subparsers.add_parser("track", help="track a face through a video",
                              description="Track head pose and action units in a video file "
                                          "(anything OpenCV reads) or a folder of images.")
    p.add_argument("video", metavar="VIDEO")
    p.add_argument("--model", metavar="MODEL.npz",
                   help="active model (default: $GLAAM_MODEL or models/generic-<mode>.npz)")
    p.add_argument("--mode", choices=("gray", "rgb"), default=None,
                   help="texture mode (default gray); with --model it must match the model's")
    p.add_argument("--out", metavar="DIR", help="output folder (default ./glaam-out/<video name>/)")
    p.add_argument("--backend", choices=("gl", "cpu"), default=None,
                   help="warp backend (default: gl if available, else cpu)")
    p.add_argument("--overlay", action="store_true", help="also write overlay.mp4")
    p.add_argument("--adapt", action="store_true",
                   help="first bootstrap a person-specific model from this video with --model as the "
                        "generic one (as `glaam train --from-video`), save it as OUT/model.npz, and "
                        "track with it; when the video has too few good fits, track with --model")
    p.add_argument("--adapt-frames", type=int, default=ADAPT_FRAMES, metavar="N",
                   help=f"with --adapt: bootstrap on the first N frames only (default {ADAPT_FRAMES}; "
                        "the bootstrap tracks them about 12 times)")
    p.add_argument("--no-teacher", action="store_true",
                   help="with --adapt: bootstrap from the model's own fits even where the landmark "
                        "teacher (glaam[teacher]) is installed")
    p.add_argument("--max-frames", type=int, default=None, metavar="N")
    p.add_argument("--fps", type=float, default=None, help="frame rate of an image folder (default 25)")
    p.add_argument("--candide", metavar="PATH", help="CANDIDE-3 model file")
    p.set_defaults(func=run)


def run(args) -> int:
    from glaam.activemodel import load_active_model
    from glaam.candide.locate import load_default_model
    from glaam.track.run import track_video
    from glaam.warp import NormalisedLayout, make_backend

    model_path = Path(args.model) if args.model else default_model_path(args.mode or "gray")
    if not model_path.is_file():
        raise GlaamError(
            f"model file not found: {model_path}; train one with `glaam train "
            f"../shared/data/faces-300w --out {model_path}` (or run `make demo`)")
    active = load_active_model(model_path)
    if args.mode and args.mode != active.mode:
        raise GlaamError(f"{model_path} is a {active.mode} model, not {args.mode}; "
                         f"train one with `glaam train ... --mode {args.mode}`")
    model = load_default_model(args.candide)
    out = Path(args.out) if args.out else Path("glaam-out") / Path(args.video).stem
    if args.adapt:
        active = adapted_model(args, model, active, out)
    backend = make_backend(args.backend, NormalisedLayout(model))
    try:
        s = track_video(args.video, active, model, backend, out, overlay=args.overlay,
                        max_frames=args.max_frames, fps=args.fps)
    finally:
        backend.close()
    print(f"{s.out}: {s.frames} frames, face found in {s.found} ({100 * s.found / max(s.frames, 1):.1f}%), "
          f"{s.frames / max(s.seconds, 1e-9):.1f} fps overall, mode {active.mode}, backend {backend.name}"
          + (" (interrupted)" if s.interrupted else ""))
    if args.model is None and not args.adapt and not os.environ.get("GLAAM_MODEL"):  # the generic default
        print(f"note: {model_path.name} is a generic model; --adapt first bootstraps a person-specific "
              f"one from the video (closer fits, several passes over it)", file=sys.stderr)
    return 130 if s.interrupted else 0


def adapted_model(args, model, generic, out: Path):
    """The person-specific model trained from the first ``--adapt-frames`` frames of
    ``args.video`` (saved as ``out/model.npz``): on frames the landmark teacher labelled
    where it is installed (:mod:`glaam.training.teacher`), else bootstrapped; ``generic``
    with a warning when they hold too few usable frames."""
    from glaam.commands.train import bootstrap_with_progress
    from glaam.io.video import open_video

    open_video(args.video, fps=args.fps).close()  # a missing or unreadable video: its one-line error now
    frames = min(args.adapt_frames, args.max_frames or args.adapt_frames)
    if frames < 3:
        raise GlaamError("--adapt needs --adapt-frames and --max-frames >= 3")
    generic.require_action_units(model, str(args.model or "the generic model"))
    from glaam.training.teacher import TeacherSettings, teach_with_progress, teacher_available

    try:
        if teacher_available() and not args.no_teacher:  # landmark labels, else the self-bootstrap
            person, report = teach_with_progress(model, generic, args.video, args.backend,
                                                 TeacherSettings(max_frames=frames))
        else:
            person, report = bootstrap_with_progress(model, generic, args.video, args.backend, max_frames=frames)
    except GlaamError as exc:
        print(f"warning: cannot adapt the model to this video ({exc}); tracking with the generic model",
              file=sys.stderr)
        return generic
    out.mkdir(parents=True, exist_ok=True)
    person.save(out / "model.npz")
    print(f"{out / 'model.npz'}: person-specific model, {report.seconds:.1f} s ({report})", file=sys.stderr)
    return person
