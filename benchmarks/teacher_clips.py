"""The landmark teacher's person models on the real clips, against the MediaPipe reference keypoints.

    python benchmarks/teacher_clips.py [--mode gray|rgb] [--model GENERIC.npz] [--clip NAME]...
                                       [--frames N] [--candidates N] [--components K]
                                       [--max-fit-error E] [--refine] [--step S] [--near-side PX] [--no-mirror]
                                       [--mirror-all] [--out DIR]

For each clip of ``../shared/data/video`` (names as ``glaam eval --clips``;
``--clip`` takes names or shell patterns), in this process:
:func:`glaam.person.teacher.teach_person_model` with the given
:class:`~glaam.person.teacher.TeacherSettings`, then
:func:`glaam.pipeline.track.track` with the person model into
``DIR/<clip>`` (default a temporary folder), then the ``glaam eval`` metric
(:mod:`glaam.eval.reference`).  Prints the eval table and, per clip, the
teacher's time, the tracking time per frame, and both against the clip's
duration.  ``glaam eval --clips --track-args=--adapt`` is the same
measurement through the command line (one process per clip, its start and
the predictor's loading included).
"""

from __future__ import annotations

import argparse
import fnmatch
import inspect
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
DATA = REPO.parent / "shared" / "data" / "video"


def components(text: str):
    value = float(text)
    return int(value) if value.is_integer() else value


def main(argv=None) -> int:
    from glaam.activemodel import default_model_path, load_active_model
    from glaam.candide.locate import load_default_model
    from glaam.eval.clips import discover_clips, table
    from glaam.eval.reference import evaluate_files, pooled_summary
    from glaam.io.video import open_video
    from glaam.pipeline.track import track
    from glaam.tracking.tracker import TrackerSettings
    from glaam.person.bootstrap import MOUTH_RESTARTS
    from glaam.person.teacher import DlibTeacher, TeacherSettings, teach_person_model
    from glaam.warp import NormalisedLayout, make_backend

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--mode", choices=("gray", "rgb"), default="gray")
    p.add_argument("--model")
    p.add_argument("--clip", action="append")
    p.add_argument("--frames", type=int, default=TeacherSettings.frames)
    p.add_argument("--candidates", type=int, default=TeacherSettings.candidates)
    p.add_argument("--components", type=components, default=TeacherSettings.components)
    p.add_argument("--max-fit-error", type=float, default=TeacherSettings.max_fit_error)
    p.add_argument("--refine", action="store_true")
    p.add_argument("--au-scale", type=float, default=None)
    p.add_argument("--ridge", type=float, default=0.0)
    p.add_argument("--step", type=float, default=TeacherSettings.perturbation_step,
                   help="the perturbation step (0: the generic model's)")
    p.add_argument("--track-restarts", action="store_true", help="the final track searches again from "
                   "each fit with the mouth moved (glaam.person.bootstrap.MOUTH_RESTARTS)")
    p.add_argument("--near-side", type=float, default=inspect.signature(DlibTeacher).parameters["near_side"].default,
                   help="the teacher's face width in its search crops (DlibTeacher's near_side)")
    p.add_argument("--no-mirror", action="store_true", help="the teacher predicts each face once, without "
                   "averaging its points with its mirror image's (DlibTeacher's mirror)")
    p.add_argument("--mirror-all", action="store_true", help="every labelled face's mirror image "
                   "predicted, not only the selected frames' (TeacherSettings.mirror_all)")
    p.add_argument("--out")
    args = p.parse_args(argv)

    generic = load_active_model(args.model or default_model_path(args.mode))
    model = load_default_model()
    settings = TeacherSettings(frames=args.frames, candidates=args.candidates, components=args.components,
                               max_fit_error=args.max_fit_error, refine=args.refine,
                               action_unit_scale=args.au_scale, perturbation_step=args.step or None, ridge=args.ridge,
                               mirror_all=args.mirror_all)
    clips = [c for c in discover_clips(DATA) if not args.clip or any(fnmatch.fnmatchcase(c[0], g) for g in args.clip)]
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="teacher-clips-"))
    train_backend = make_backend(None, NormalisedLayout(model))
    track_backend = make_backend(None, NormalisedLayout(model))
    t = time.perf_counter()
    teacher = DlibTeacher(near_side=args.near_side, mirror=not args.no_mirror)
    print(f"teacher loaded in {time.perf_counter() - t:.2f} s", file=sys.stderr)
    rows, evals, totals = [], [], [0.0, 0.0, 0.0]
    for name, video, ref in clips:
        with open_video(video) as v:
            duration = (v.n_frames or 0) / v.fps
        teacher.reset()
        t = time.perf_counter()
        person, report = teach_person_model(model, generic, train_backend, video, settings, teacher=teacher)
        teach_s = time.perf_counter() - t
        s = track(video, person, out=out / name, candide=model, backend=track_backend, keep_frames=False,
                  settings=TrackerSettings(restarts=MOUTH_RESTARTS) if args.track_restarts else None)
        e = evaluate_files(out / name, ref, name=name)
        evals.append(e)
        rows.append((name, e.summary()))
        totals[0] += duration
        totals[1] += teach_s
        totals[2] += s.seconds
        print(f"{name}: {duration:.1f} s clip, teacher {teach_s:.2f} s ({teach_s / duration:.2f}x; "
              + ", ".join(f"{k} {v:.2f}" for k, v in report.timings.items())
              + f"), track {1000 * s.seconds / max(s.n_frames, 1):.2f} ms/frame ({s.seconds / duration:.2f}x); "
              f"{report}", file=sys.stderr, flush=True)
    if len(evals) > 1:
        rows.append(("**all** (pooled)", pooled_summary(evals)))
    print(table(rows, {}))
    print(f"\nsummed: {totals[0]:.1f} s of clips, teacher {totals[1]:.1f} s ({totals[1] / totals[0]:.3f}x), "
          f"track {totals[2]:.1f} s ({totals[2] / totals[0]:.3f}x); settings {settings}, mode {generic.mode}")
    train_backend.close()
    track_backend.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
