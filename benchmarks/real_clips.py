"""The tracker on the real clips, against the MediaPipe reference keypoints.

    python benchmarks/real_clips.py --model MODEL.npz [--clip NAME]... [--max-frames N]
                                    [--bootstrap [--rounds N] [--keep N] [--no-placement] [--no-yaw-bins]
                                                 [--no-restarts | --restarts SPEC] [--placement=M,W ...]]
                                    [--backend cpu] [--detector auto|haar|glaam]
                                    [--perturb SEED] [--no-lip-contact] [--track-restarts SPEC]

Runs :class:`glaam.tracking.tracker.Tracker` in-process over each clip of
``../shared/data/video`` (``cap12_edit``, ``cap13_edit2``, ``grid_<stem>``;
``--clip`` takes names or shell patterns, default every clip) and prints the
``glaam eval`` table (:mod:`glaam.commands.eval`: median / p90 error over the
inter-ocular distance, frames above 0.10, inner-lip r) plus, per clip, the
iterations per frame (mean and max), re-initialisations, and ms per frame.
Nothing is written; ``glaam eval --clips --model M.npz`` is the same
measurement through the command line (subprocesses, full clips, files).

``--bootstrap`` first adapts the model to each clip's person
(:func:`glaam.person.bootstrap.bootstrap_person_model`: track, keep
well-converged frames, retrain; in the last round also choose the mouth
position and width, unless ``--no-placement``) and tracks with the
result; the table then shows generic and person-specific rows side by side.
``--no-yaw-bins`` ranks each frame's error against all frames' when the
bootstrap picks its training frames, not against its yaw bin's
(:data:`glaam.person.bootstrap.YAW_BIN`), for comparison.
``--placement=M,W`` (with the ``=``: M is usually negative), repeated, gives
the mouth placements to try instead of
:data:`glaam.person.bootstrap.PLACEMENTS` (the first is the prior; one
alone skips the choice).  Each clip's log line also gives where the mesh's
mouth sits against the reference's (:func:`mouth_registration`), which the
error metric does not see.
``--no-restarts`` bootstraps without the tracker's mouth restarts
(:data:`glaam.person.bootstrap.MOUTH_RESTARTS`), ``--restarts SPEC``
with others, for comparison.

``--perturb SEED`` multiplies every entry of the generic model's update
matrix by ``1 + 1e-5 n`` (``n`` standard normal, seeded): a change the size
of what another CPU's BLAS and OpenCV kernels make of the same training.
Runs with a few seeds show how much of a clip's result is chance.
``--no-lip-contact`` lets the inner lips cross (:mod:`glaam.candide.lips`),
for comparison.  ``--track-restarts SPEC`` gives the tracking itself (every
row, not only the bootstrap) restarts, SPEC as for ``--restarts``.
"""

from __future__ import annotations

import argparse
import dataclasses
import fnmatch
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from glaam.activemodel import default_model_path  # noqa: E402
from glaam.eval.clips import DEFAULT_DATA as DATA  # noqa: E402


def make_detector(model, which: str):
    from glaam.detect.detectors import default_detector, haar_detector

    return haar_detector(model) if which == "haar" else default_detector(model)


def parse_restarts(text: str):
    """``'a:0.3;b:-0.2,c:1'`` -> ``((("a", 0.3),), (("b", -0.2), ("c", 1.0)))`` (TrackerSettings.restarts)."""
    try:
        return tuple(tuple((unit.strip(), float(change)) for unit, change in (pair.split(":") for pair in r.split(",")))
                     for r in text.split(";") if r.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'unit:change[,unit:change][;...]', got {text!r}") from None


def perturbed(active, seed: int, size: float = 1e-5):
    """``active`` with its update matrix scaled entry by entry by ``1 + size * N(0, 1)``."""
    import dataclasses

    noise = np.random.default_rng(seed).standard_normal(active.update.shape)
    return dataclasses.replace(active, update=(active.update * (1.0 + size * noise)).astype(active.update.dtype))


def run_clip(video, active, model, backend, detector, max_frames=None, settings=None):
    """Track one clip in memory: ``(Track, stats dict)``."""
    from glaam.eval.reference import Track
    from glaam.tracking.tracker import Tracker
    from glaam.tracking.video import track_video

    tracker = Tracker(model, active, backend, detector=detector, settings=settings)
    result = track_video(tracker, video, max_frames=max_frames)
    track = Track(Path(video), result.index, result.landmarks, result.success)
    its = result.iterations
    return track, {"it_mean": float(its.mean()), "it_max": int(its.max()),
                   "reinit": sum(r.reinit for r in result.frames), "ms": float(result.ms_frame.mean()),
                   "found": result.found, "n": result.n_frames}


def clips(patterns):
    from glaam.eval.clips import discover_clips

    out = [c for c in discover_clips(DATA) if not patterns or any(fnmatch.fnmatchcase(c[0], p) for p in patterns)]
    if not out:
        raise SystemExit(f"no clip matches {patterns}")
    return out


#: Reference keypoints whose mean offsets locate the mesh's eyes and mouth (:func:`mouth_registration`).
EYE_KEYPOINTS = ("eye_outer_l", "eye_inner_l", "eye_inner_r", "eye_outer_r")
LIP_MIDDLE_KEYPOINTS = ("upper_lip_outer", "upper_lip_inner", "lower_lip_inner", "lower_lip_outer")


def mouth_registration(ev) -> tuple[float, float]:
    """Where the mesh's mouth sits against the reference's, as the error metric cannot see it.

    The metric removes each keypoint's mean offset, so a mouth placed too low
    or too wide over the whole clip costs nothing there.  Returns ``(dy, dw)``
    over the clip's median inter-ocular distance: the lip middles' mean offset
    minus the eyes' (frame pixels, y down; positive: the mesh's mouth lower),
    and how much wider the mesh's mouth corners are than the reference's.
    """
    names = [k.name for k in ev.keypoints]
    off = dict(zip(names, ev.offsets))
    iod = float(np.nanmedian(ev.iod))
    dy = np.mean([off[n][1] for n in LIP_MIDDLE_KEYPOINTS]) - np.mean([off[n][1] for n in EYE_KEYPOINTS])
    dw = off["mouth_corner_l"][0] - off["mouth_corner_r"][0]
    return float(dy / iod), float(dw / iod)


def parse_placement(text: str):
    """``'-1,2'`` -> ``(-1.0, 2.0)``: one placement's offsets, in PLACEMENT_UNITS order."""
    try:
        m, w = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected M,W (two numbers), got {text!r}") from None
    return m, w


def evaluate_track(name, track, ref_csv, max_frames=None):
    from glaam.eval.reference import evaluate, load_keypoints, load_reference

    kps = load_keypoints(ref_csv.parent / "keypoints.csv")
    ref = load_reference(ref_csv, kps)
    if max_frames is not None:
        keep = ref.frames < max_frames
        ref.frames, ref.found, ref.points = ref.frames[keep], ref.found[keep], ref.points[keep]
    return evaluate(ref, track, kps, name)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=str(default_model_path("gray")),
                    help="the generic model (default: the one `glaam track` uses, which `make demo` trains)")
    ap.add_argument("--clip", action="append")
    ap.add_argument("--max-frames", type=int, default=None)
    ap.add_argument("--backend", default="cpu")
    ap.add_argument("--detector", choices=("auto", "haar", "glaam"), default="auto")
    ap.add_argument("--bootstrap", action="store_true", help="also track with a per-clip bootstrapped model")
    ap.add_argument("--rounds", type=int, default=3, help="bootstrap rounds")
    ap.add_argument("--keep", type=int, default=40, help="bootstrap frames kept")
    placement = ap.add_mutually_exclusive_group()
    placement.add_argument("--no-placement", action="store_true",
                           help="bootstrap without adapting the mouth position and width (the generic shape)")
    placement.add_argument("--placement", type=parse_placement, action="append", metavar="M,W",
                           help="a mouth placement to try (mouth_vertical_position, mouth_width offsets), "
                                "instead of PLACEMENTS; repeat for several, the first is the prior")
    ap.add_argument("--placement-margin", type=float, default=None, metavar="F",
                    help="how much lower (fraction) another mouth placement's mean error must be "
                         "(default: glaam.person.bootstrap.PLACEMENT_MARGIN)")
    ap.add_argument("--no-yaw-bins", action="store_true",
                    help="bootstrap ranking every frame's error against all frames, not within its yaw bin")
    ap.add_argument("--perturb", type=int, default=None, metavar="SEED",
                    help="scale the generic update matrix's entries by 1 + 1e-5 N(0, 1) (seeded)")
    ap.add_argument("--no-lip-contact", action="store_true", help="let the inner lips cross")
    ap.add_argument("--track-restarts", type=parse_restarts, default=(), metavar="SPEC",
                    help="restarts for the tracking itself (default none), SPEC as for --restarts")
    restarts = ap.add_mutually_exclusive_group()
    restarts.add_argument("--no-restarts", dest="restarts", action="store_const", const=(),
                          help="bootstrap without the tracker's mouth restarts "
                               "(glaam.person.bootstrap.MOUTH_RESTARTS)")
    restarts.add_argument("--restarts", type=parse_restarts, default=None, metavar="SPEC",
                          help="the bootstrap's restarts instead of MOUTH_RESTARTS: "
                               "'unit:change[,unit:change][;...]', e.g. 'upper_lip_raiser:0.3;jaw_drop:-0.2'")
    args = ap.parse_args(argv)

    from glaam.activemodel import load_active_model
    from glaam.candide.locate import load_default_model
    from glaam.eval.clips import acceptance, acceptance_text, table
    from glaam.eval.reference import pooled_summary
    from glaam.tracking.search import SearchSettings
    from glaam.tracking.tracker import TrackerSettings
    from glaam.warp import NormalisedLayout, make_backend

    model = load_default_model()
    active = load_active_model(args.model)
    if args.perturb is not None:
        active = perturbed(active, args.perturb)
    settings = TrackerSettings(search=SearchSettings(lip_contact=not args.no_lip_contact))
    track_settings = dataclasses.replace(settings, restarts=args.track_restarts)
    backend = make_backend(args.backend, NormalisedLayout(model))
    detector = make_detector(model, args.detector)
    rows, evals, extra = [], {}, []
    grid = set()
    for name, video, ref in clips(args.clip):
        if name.startswith("grid"):
            grid.add(name)
        variants = [("", active)]
        if args.bootstrap:
            from glaam.person.bootstrap import YAW_BIN, BootstrapSettings, bootstrap_person_model

            t0 = time.perf_counter()
            options = {"rounds": args.rounds, "keep": args.keep, "max_frames": args.max_frames,
                       "yaw_bin": None if args.no_yaw_bins else YAW_BIN, "tracker": settings}
            if args.restarts is not None:
                options["restarts"] = args.restarts
            if args.no_placement:
                options["placements"] = ()
            if args.placement:
                options["placements"] = tuple(args.placement)
            if args.placement_margin is not None:
                options["placement_margin"] = args.placement_margin
            person, info = bootstrap_person_model(model, active, backend, video, BootstrapSettings(**options),
                                                  detector=detector)
            print(f"{name}: bootstrap {time.perf_counter() - t0:.1f} s, {info}", file=sys.stderr)
            variants.append(("+boot", person))
        for tag, am in variants:
            track, st = run_clip(video, am, model, backend, detector, args.max_frames, track_settings)
            ev = evaluate_track(name + tag, track, ref, args.max_frames)
            evals[name + tag] = ev
            if name.startswith("grid"):
                grid.add(name + tag)
            rows.append((name + tag, ev.summary()))
            extra.append(f"{name + tag}: it/frame mean {st['it_mean']:.2f} max {st['it_max']}, "
                         f"reinit {st['reinit']}, found {st['found']}/{st['n']}, {st['ms']:.1f} ms/frame, "
                         f"lip r of the offset-removed distance {ev.lip_r_distance:.3f}, "
                         "mouth registration dy {:+.3f} IOD (+: lower), width {:+.3f} IOD (+: wider)".format(
                             *mouth_registration(ev)))
            print(extra[-1], file=sys.stderr, flush=True)
    per_clip = dict(rows)
    pooled = {}
    if len(evals) > 1:
        pooled["all"] = pooled_summary(list(evals.values()))
    print(table(rows + [(f"**{k}** (pooled)", v) for k, v in pooled.items()], {}))
    print()
    print(acceptance_text(acceptance(per_clip, pooled, {}, grid)))
    print()
    print("\n".join(extra))
    backend.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
