"""``glaam animate``: replay a FAP file on the CANDIDE-3 model (MPEG-4 decoder side).

Renders the model deformed by each frame's FAPs and turned by the head
FAPs 48-50 (see :mod:`glaam.fap.animate`) into a video, optionally with the
source video beside it (frames paired by index; a shorter video pads with
black).  The output appears under its final name only when complete.
"""

from __future__ import annotations

import time

from glaam.commands.argtypes import frame_rate, frame_size
from glaam.errors import GlaamError


def add_parser(subparsers):
    from glaam.fap.animate import TEXTURES

    p = subparsers.add_parser(
        "animate", help="render the CANDIDE-3 model driven by a FAP file (optionally beside the video)",
        description="Play an MPEG-4 FAP file (as `glaam track` writes) on the CANDIDE-3 model: "
                    "each frame's FAPs deform the model, FAPs 48-50 turn the head. "
                    "Writes an .mp4 (mp4v) or .avi (MJPG) video.")
    p.add_argument("fap", metavar="TRACK.fap", help="FAP file")
    p.add_argument("--out", metavar="ANIM.mp4", required=True, help="output video (.mp4, .m4v, .mov, .mkv, .avi)")
    p.add_argument("--beside", metavar="VIDEO", help="show this video (or image folder) to the left, "
                                                    "scaled to the same height")
    p.add_argument("--size", type=frame_size, default=(480, 480), metavar="WxH",
                   help="size of the model panel (default 480x480)")
    p.add_argument("--fps", type=frame_rate, default=None, metavar="F",
                   help="frame rate (default: the FAP file's)")
    p.add_argument("--backend", choices=("gl", "cpu"), default=None,
                   help="renderer (default: gl if a GL context can be made, else cpu)")
    p.add_argument("--texture", choices=TEXTURES, default="auto",
                   help="face texture: the astronaut photo, or a synthetic skin (default auto: "
                        "astronaut when scikit-image is installed)")
    p.add_argument("--candide", metavar="PATH", help="CANDIDE-3 model file")
    p.set_defaults(func=run)


def run(args) -> int:
    from tqdm import tqdm

    from glaam.candide.locate import load_default_model
    from glaam.fap.animate import write_animation
    from glaam.synth.sequence import resolve_backend

    model = load_default_model(args.candide)
    backend = resolve_backend(args.backend or "auto")
    start = time.perf_counter()
    try:
        s = write_animation(args.fap, args.out, model, args.size, args.fps, backend, args.texture, args.beside,
                            progress=lambda rows: tqdm(rows, unit="frame", desc="animate", disable=None))
    except OSError as exc:
        raise GlaamError(f"cannot write {args.out}: {exc.strerror or exc}") from None
    elapsed = time.perf_counter() - start
    note = ""
    if s["frames"] != s["header_frames"]:
        note += f"; the header says {s['header_frames']} frames"
    if s["video_frames"] is not None and s["video_frames"] < s["frames"]:
        note += f"; the video has only {s['video_frames']}, black after"
    print(f"wrote {s['frames']} frames {s['size'][0]}x{s['size'][1]} at {s['fps']:g} fps to {args.out} "
          f"({s['backend']} renderer, {s['texture']} texture; "
          f"{1e3 * elapsed / max(s['frames'], 1):.1f} ms/frame{note})")
    return 0
