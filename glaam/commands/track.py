"""``glaam track``: head pose and action units for every frame of a video."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from glaam.commands.argtypes import frame_rate


def add_parser(subparsers):
    p = subparsers.add_parser("track", help="track a face through a video",
                              description="Track head pose and action units in a video file "
                                          "(anything OpenCV reads) or a folder of images.")
    p.add_argument("video", metavar="VIDEO")
    p.add_argument("--out", metavar="DIR", help="output folder (default ./glaam-out/<video name>/)")
    add_track_options(p)
    p.set_defaults(func=run)


def add_track_options(p) -> None:
    """The options of one video's tracking, which ``glaam batch`` passes through to every job."""
    p.add_argument("--model", metavar="MODEL.npz",
                   help="active model (default: $GLAAM_MODEL, else generic-<mode>.npz in the user data "
                        "folder's models/, which `make demo` trains)")
    p.add_argument("--mode", choices=("gray", "rgb"), default=None,
                   help="texture mode (default gray); with --model it must match the model's")
    p.add_argument("--backend", choices=("gl", "cpu"), default=None,
                   help="warp backend (default: gl on a GPU, cpu on a software GL renderer or without GL)")
    p.add_argument("--overlay", action="store_true", help="also write overlay.mp4")
    p.add_argument("--adapt", action=argparse.BooleanOptionalAction, default=None,
                   help="first learn a person model from this video with --model as the generic one "
                        "(as `glaam train --from-video`), save it as OUT/model.npz (reused by the next run "
                        "on the same video and generic model), and track with it; when the video has too "
                        "few good fits, track with --model.  Default: adapt unless --model is a person "
                        "model")
    p.add_argument("--adapt-frames", type=int, default=None, metavar="N",
                   help="when adapting: learn from the first N frames only (default: the whole video "
                        "with the teacher; a minute of video at 25 fps for the bootstrap, which tracks "
                        "them about 12 times)")
    p.add_argument("--teacher", action=argparse.BooleanOptionalAction, default=None,
                   help="use dlib's landmark teacher (glaam[teacher]; the default where it is installed): "
                        "when adapting, learn from frames it labelled, and when the tracker (re)finds a "
                        "face or its error jumps, also start from its landmarks there; --no-teacher: "
                        "learn from the generic model's own fits, and start from the detector's box alone")
    p.add_argument("--max-frames", type=int, default=None, metavar="N")
    p.add_argument("--fps", type=frame_rate, default=None,
                   help="frame rate of an image folder (default 25); for a video file it replaces "
                        "the file's own rate")
    p.add_argument("--candide", metavar="PATH", help="CANDIDE-3 model file")


def track_options(args) -> dict:
    """:func:`glaam.pipeline.track.track`'s keyword arguments from :func:`add_track_options`' options."""
    return {"model": args.model, "mode": args.mode, "adapt": args.adapt, "adapt_frames": args.adapt_frames,
            "candide": args.candide, "backend": args.backend, "overlay": args.overlay,
            "teacher": args.teacher, "max_frames": args.max_frames, "fps": args.fps}


def run(args) -> int:
    from glaam.pipeline.track import track

    out = Path(args.out) if args.out else Path("glaam-out") / Path(args.video).stem
    result = track(args.video, out=out, keep_frames=False, progress=True, **track_options(args))
    print(f"{result.out}: {result}")
    if result.status.startswith("input ended early"):
        print(f"glaam: warning: {args.video}: {result.status} (a truncated or corrupt video?); "
              f"the outputs hold the {result.n_frames} frames read", file=sys.stderr)
    if args.adapt is False and args.model is None and not os.environ.get("GLAAM_MODEL"):
        print("note: --no-adapt tracked with the generic model; without it a person model is learnt from "
              "the video first (closer fits, expressions)", file=sys.stderr)
    return 128 + result.signum if result.signum is not None else 0
