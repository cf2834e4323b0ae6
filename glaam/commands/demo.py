"""``glaam demo``: synthesise, train, track and report, end to end (``make demo``)."""

from __future__ import annotations


def add_parser(subparsers):
    p = subparsers.add_parser("demo", help="the whole pipeline end to end into one folder")
    p.add_argument("--out", default="demo-out", metavar="DIR")
    p.add_argument("--frames", type=int, default=300, help="frames of the synthetic sequences")
    p.add_argument("--candide", metavar="PATH", help="CANDIDE-3 model file")
    p.set_defaults(func=run)


def run(args) -> int:
    from glaam.errors import GlaamError
    from glaam.pipeline.demo import run_demo

    if args.frames < 30:
        raise GlaamError("--frames must be >= 30")
    run_demo(args.out, args.candide, args.frames)
    return 0
