"""``glaam bench``: the paper's Table 1, convergence rates, warp timings.

* ``glaam bench [VIDEO]``: Table 1 (:mod:`glaam.bench.table1`).  Without
  VIDEO a synthetic astronaut sequence is rendered (``--frames``, default
  300, ``--size``, default 640x480) and person-specific gray and RGB models
  are trained on it; the tracker starts from the truth of frame 0.  VIDEO
  may be a ``glaam synth`` folder (same treatment, its truth used), or any
  video file / image folder (``--model-gray``, ``--model-rgb``; default
  the default generic models, :func:`glaam.activemodel.default_model_path`;
  tracked from the colour detector).
* ``glaam bench convergence``: frequency of convergence against the initial
  displacement (:mod:`glaam.bench.convergence`).
* ``glaam bench warp``: microseconds per warp (:mod:`glaam.bench.warp`).

A file or folder literally named ``warp`` or ``convergence`` is given as
``./warp``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from glaam.commands.argtypes import frame_size as _size
from glaam.commands.argtypes import positive_int as _positive
from glaam.errors import GlaamError

TARGETS = ("warp", "convergence")
DEFAULT_OUT = Path("glaam-out") / "bench"




def add_parser(subparsers):
    p = subparsers.add_parser(
        "bench", help="benchmarks: Table 1 (default), `convergence`, `warp`",
        description="`glaam bench [VIDEO]` reproduces the paper's Table 1 (iterations and times per "
                    "frame, RGB and grayscale, every backend); `glaam bench convergence` measures the "
                    "frequency of convergence against the initial displacement; `glaam bench warp` "
                    "times single warps.")
    p.add_argument("target", nargs="?", default=None, metavar="VIDEO|convergence|warp",
                   help="a video (file, image folder or glaam synth folder) for Table 1, "
                        "or `convergence`, or `warp`; default: Table 1 on a synthesized sequence")
    p.add_argument("--out", metavar="DIR",
                   help=f"output folder (default {DEFAULT_OUT}/ or {DEFAULT_OUT}/convergence/)")
    p.add_argument("--frames", type=_positive, default=None, metavar="N",
                   help="Table 1: frames synthesized (default 300) or at most tracked from VIDEO; "
                        "convergence: frames of its synthetic sequence (default 240)")
    p.add_argument("--size", type=_size, default=(640, 480), metavar="WxH",
                   help="size of a synthesized sequence (default 640x480)")
    p.add_argument("--seed", type=int, default=0, help="synthetic motion / perturbation seed (default 0)")
    p.add_argument("--backend", choices=("gl", "cpu"), default=None,
                   help="Table 1: only this backend (default: every available one); "
                        "convergence: the search's backend (default cpu)")
    t1 = p.add_argument_group("Table 1")
    t1.add_argument("--model-gray", metavar="MODEL.npz", help="grayscale active model for VIDEO")
    t1.add_argument("--model-rgb", metavar="MODEL.npz", help="RGB active model for VIDEO")
    t1.add_argument("--warmup", type=int, default=5, metavar="N",
                    help="frames left out at the start of each run (default 5)")
    t1.add_argument("--runs", type=_positive, default=1, metavar="N",
                    help="track each column N times and report the fastest run (default 1)")
    t1.add_argument("--peer", choices=("mediapipe",), default=None,
                    help="also time a peer tracker on the same frames (needs it installed)")
    cv = p.add_argument_group("convergence")
    cv.add_argument("--faces", type=_positive, default=30, metavar="N",
                    help="held-out test faces (odd frames; default 30)")
    cv.add_argument("--levels", type=_positive, default=10, metavar="N",
                    help="initial displacements per parameter group (default 10)")
    cv.add_argument("--groups", default=None, metavar="G,G",
                    help="parameter groups (default rx,ry,rz,tx,ty,scale,au)")
    cv.add_argument("--threshold-px", type=float, default=1.0, metavar="PX",
                    help="converged when the final median vertex error is below this (default 1)")
    wp = p.add_argument_group("warp")
    wp.add_argument("--repeats", type=int, default=2000, help="timed warps per backend and mode")
    wp.add_argument("--json", metavar="FILE", help="also write the rows as JSON")
    p.add_argument("--candide", metavar="PATH", help="CANDIDE-3 model file")
    p.set_defaults(func=run)


def run(args) -> int:
    if args.target == "warp":
        return run_warp(args)
    if args.target == "convergence":
        return run_convergence(args)
    return run_table1(args)


# ------------------------------------------------------------------ warp

def run_warp(args) -> int:
    from glaam.bench.machine import machine_description
    from glaam.bench.warp import format_rows, run_warp_benchmark
    from glaam.candide.locate import load_default_model
    from glaam.io.atomic import atomic_write_text

    if args.repeats < 10:
        raise GlaamError("--repeats must be >= 10")
    model = load_default_model(args.candide)
    rows = run_warp_benchmark(model, args.repeats)
    machine = machine_description()
    print(f"glaam bench warp: 40x42 normalised texture from a 640x480 frame; "
          f"CPU {machine['cpu']} ({machine['cores']} cores), GL {machine['gl_renderer']}")
    print(format_rows(rows))
    if args.json:
        atomic_write_text(args.json, json.dumps({"machine": machine, "rows": rows}, indent=2) + "\n")
    return 0


# ------------------------------------------------------------------ Table 1

def _load_models(args, model) -> dict:
    from glaam.activemodel import default_model_path, load_active_model

    actives = {}
    for mode, given in (("rgb", args.model_rgb), ("gray", args.model_gray)):
        path = Path(given) if given else default_model_path(mode)
        if given or path.is_file():
            actives[mode] = load_active_model(path)
            if actives[mode].mode != mode:
                raise GlaamError(f"--model-{mode} {path} is a {actives[mode].mode} model")
    if not actives:
        raise GlaamError("Table 1 on a video needs active models: --model-gray M and/or --model-rgb M "
                         "(train them with `glaam train`)")
    return actives


def run_table1(args) -> int:
    from glaam.bench import table1
    from glaam.candide.locate import load_default_model
    from glaam.synth.astronaut import DEFAULT_FRAMES, synthesize_astronaut
    from glaam.training.sequence import TRAIN_STRIDE, train_on_sequence

    table1.check_peer(args.peer)  # before any work: a missing peer is reported at once
    if args.warmup < 0:
        raise GlaamError("--warmup must be >= 0")
    out = Path(args.out) if args.out else DEFAULT_OUT
    if out.exists() and not out.is_dir():
        raise GlaamError(f"--out {out} exists and is not a folder")
    model = load_default_model(args.candide)
    backends = (args.backend,) if args.backend else ("gl", "cpu")
    truth, max_frames = None, args.frames
    given_models = args.model_gray or args.model_rgb
    if args.target is None:
        if args.frames is not None and args.frames <= args.warmup:
            raise GlaamError(f"--frames must exceed --warmup ({args.warmup})")
        n = args.frames or DEFAULT_FRAMES
        seq_dir = synthesize_astronaut(out / "sequence", model, n, args.size, args.seed, progress=True)
        max_frames = None
        source = (f"a synthesized astronaut sequence ({out / 'sequence'}, glaam synth --frames {n} "
                  f"--size {args.size[0]}x{args.size[1]} --seed {args.seed})")
    else:
        target = Path(args.target)
        if not target.exists():
            raise GlaamError(f"video not found: {target} (targets: a video, `convergence` or `warp`)")
        seq_dir = target if target.is_dir() and (target / "sequence.json").is_file() else None
        source = str(target)
    if seq_dir is not None:
        from glaam.synth import load_sequence

        truth = load_sequence(seq_dir)
        video = truth.video_path
        if given_models:
            actives = _load_models(args, model)
        else:
            # trained on a second sequence (another seed): the tracked frames are never training data
            train_seed = truth.meta.get("seed", args.seed) + 1
            train_dir = synthesize_astronaut(out / "sequence-train", model, len(truth.frames),
                                                    tuple(truth.meta.get("size", args.size)), train_seed,
                                                    progress=True)
            actives = train_on_sequence(model, train_dir, progress=True)
            for mode, active in actives.items():
                active.save(out / "models" / f"person-{mode}.npz")
            source += (f"; person-specific models trained on a second sequence (seed {train_seed}, "
                       f"every {TRAIN_STRIDE} frames, no mirroring)")
    else:
        video = target
        actives = _load_models(args, model)
    report, columns = table1.run_table1(model, video, actives, backends, max_frames, args.warmup,
                                        truth, args.peer, source, progress=True, runs=args.runs)
    written = table1.write_table1(report, columns, out)
    text = table1.format_table1(report)
    print(text.split("\n## ")[0].rstrip())
    for u in report["unavailable"]:
        print(f"backend {u['backend']} unavailable: {u['error']}", file=sys.stderr)
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


# ------------------------------------------------------------------ convergence

def run_convergence(args) -> int:
    from glaam.bench import convergence
    from glaam.candide.locate import load_default_model

    groups = convergence.GROUPS
    if args.groups:
        groups = tuple(g.strip() for g in args.groups.split(",") if g.strip())
        bad = [g for g in groups if g not in convergence.GROUPS]
        if bad or not groups:
            raise GlaamError(f"--groups: unknown {', '.join(bad) or '(none given)'}; "
                             f"choose from {', '.join(convergence.GROUPS)}")
    out = Path(args.out) if args.out else DEFAULT_OUT / "convergence"
    if out.exists() and not out.is_dir():
        raise GlaamError(f"--out {out} exists and is not a folder")
    model = load_default_model(args.candide)
    report, written = convergence.run_experiment(
        model, out, n_faces=args.faces, n_frames=args.frames or convergence.DEFAULT_FRAMES,
        size=args.size, groups=groups, levels=args.levels, threshold_px=args.threshold_px,
        backend=args.backend or "cpu", seed=args.seed, progress=True)
    print(convergence.format_summary(report))
    print("wrote " + ", ".join(str(p) for p in written))
    return 0
