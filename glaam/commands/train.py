"""``glaam train``: an active model from annotated faces or a synthetic sequence."""

from __future__ import annotations

import sys

from glaam.errors import GlaamError

#: Eigentextures of a bootstrapped model unless --components is given: one
#: person's frames vary little, and every eigentexture projects out part of
#: the action units' gradients (measured on the real clips: 0.8 or none at all
#: track the lips better than 0.95).
BOOTSTRAP_COMPONENTS = "0"


def _components(text: str) -> int | float:
    try:
        value = float(text)
    except ValueError:
        raise GlaamError(f"--components: expected a count or a variance fraction, got {text!r}") from None
    if value.is_integer() and value >= 1:
        return int(value)
    if 0 < value < 1:
        return value
    raise GlaamError(f"--components: expected a count >= 1 or a fraction in (0, 1), got {text}")


def add_parser(subparsers):
    p = subparsers.add_parser(
        "train", help="train an active model (eigentextures and update matrix)",
        description="Train from images with 68-point landmarks (.pts/.ljson, faces.csv folders), "
                    "adaptation files (*.adaptation.json) or synthetic sequences (glaam synth); "
                    "or, with --from-video VIDEO --model GENERIC.npz, bootstrap a person-specific "
                    "model: track the video with the generic model, keep well-converged frames "
                    "spread over it, retrain on them, repeat (--rounds).")
    p.add_argument("inputs", nargs="*", metavar="INPUT")
    p.add_argument("--out", required=True, metavar="MODEL.npz")
    p.add_argument("--mode", choices=("gray", "rgb"), default="gray")
    p.add_argument("--backend", choices=("gl", "cpu"), default=None,
                   help="warp backend (default: gl on a hardware GPU, else cpu)")
    p.add_argument("--components", default=None, metavar="K",
                   help="eigentextures to keep: a count, or a variance fraction (default 0.95; "
                        f"with --from-video {BOOTSTRAP_COMPONENTS}, where 0 is allowed)")
    p.add_argument("--mirror", choices=("auto", "yes", "no"), default="auto",
                   help="add mirrored copies of the faces (auto: for photos of many people, "
                        "not for a synthetic sequence of one)")
    p.add_argument("--stride", type=int, default=5, help="use every n-th frame of a synthetic sequence")
    p.add_argument("--candide", metavar="PATH", help="CANDIDE-3 model file")
    b = p.add_argument_group("bootstrap from a video (person-specific model)")
    b.add_argument("--from-video", metavar="VIDEO", help="the person's video (instead of INPUTs)")
    b.add_argument("--model", metavar="GENERIC.npz", help="with --from-video: the generic model that "
                   "tracks it first (its mode is used; --mode is ignored)")
    b.add_argument("--rounds", type=int, default=3, help="track-and-retrain rounds (default 3)")
    b.add_argument("--keep", type=int, default=40, help="frames kept per round (default 40)")
    b.add_argument("--max-frames", type=int, default=None, metavar="N",
                   help="use only the first N frames of the video")
    p.set_defaults(func=run)


def run(args) -> int:
    if args.from_video is not None or args.model is not None:
        return run_bootstrap(args)
    if not args.inputs:
        raise GlaamError("give training INPUTs, or --from-video VIDEO --model GENERIC.npz")
    from tqdm import tqdm

    from glaam.candide.locate import load_default_model
    from glaam.io.atomic import output_file
    from glaam.training.faces import collect_faces
    from glaam.training.trainer import train_active_model
    from glaam.warp import NormalisedLayout, make_backend

    components = _components(args.components or "0.95")
    if not args.out.endswith(".npz"):
        raise GlaamError(f"--out must name a .npz file, got {args.out}")
    if args.stride < 1:
        raise GlaamError("--stride must be >= 1")
    output_file(args.out)  # a bad --out: its one-line error before training
    model = load_default_model(args.candide)
    backend = make_backend(args.backend, NormalisedLayout(model))
    faces = collect_faces(model, args.inputs, stride=args.stride)
    for name, why in faces.skipped:
        print(f"skipped {name}: {why}", file=sys.stderr)
    with tqdm(total=len(faces.sources), unit="face", desc=f"train {args.mode}/{backend.name}",
              file=sys.stderr, disable=None) as bar:
        active, report = train_active_model(
            model, faces.sources, args.mode, backend, components,
            mirror={"auto": None, "yes": True, "no": False}[args.mirror],
            progress=bar.update, on_skip=lambda name, why: bar.write(f"skipped {name}: {why}", file=sys.stderr),
            record_range=True)  # kept by a person model (no face mirrored): its labels are annotations
    active.save(args.out)
    t = active.texture
    print(f"{args.out}: {report.faces_used} faces ({len(report.faces_skipped)} skipped), mode {args.mode}, "
          f"backend {backend.name}, {t.n_components} eigentextures keeping {100 * t.variance_kept:.1f}% "
          f"of the variance, {report.seconds:.1f} s")
    backend.close()
    return 0


def run_bootstrap(args) -> int:
    from pathlib import Path

    from glaam.activemodel import load_active_model
    from glaam.candide.locate import load_default_model
    from glaam.io.atomic import output_file
    from glaam.person.bootstrap import BootstrapSettings
    from glaam.pipeline.track import person_model
    from glaam.warp import NormalisedLayout

    if args.from_video is None or args.model is None:
        raise GlaamError("--from-video VIDEO and --model GENERIC.npz go together")
    if args.inputs:
        raise GlaamError("--from-video takes no training INPUTs")
    if not args.out.endswith(".npz"):
        raise GlaamError(f"--out must name a .npz file, got {args.out}")
    if not Path(args.from_video).exists():
        raise GlaamError(f"video not found: {args.from_video}")
    if args.rounds < 1 or args.keep < 2:
        raise GlaamError("--rounds must be >= 1 and --keep >= 2")
    if args.max_frames is not None and args.max_frames < 3:
        raise GlaamError("--max-frames must be >= 3")
    raw = args.components or BOOTSTRAP_COMPONENTS
    components = 0 if raw.strip() in ("0", "0.0") else _components(raw)
    generic = load_active_model(args.model)
    model = load_default_model(args.candide)
    output_file(args.out)  # a bad --out: its one-line error before the bootstrap
    generic.require_action_units(model, args.model)
    generic.require_layout(NormalisedLayout(model), args.model)
    settings = BootstrapSettings(rounds=args.rounds, keep=args.keep, components=components,
                                 max_frames=args.max_frames)
    active, report = person_model(args.from_video, generic, model, args.backend, settings)
    active.save(args.out)
    last = report.rounds[-1]
    print(f"{args.out}: person-specific model from {args.from_video}, {len(last.kept)} frames, "
          f"{args.rounds} round(s), {active.texture.n_components} eigentextures, mode {active.mode}, "
          f"{report.seconds:.1f} s ({report})")
    return 0
