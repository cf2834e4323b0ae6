"""Tracking a whole video into an output folder: the loop behind ``glaam track``."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

from glaam.activemodel import ActiveModel
from glaam.candide.model import CandideModel
from glaam.errors import GlaamError
from glaam.warp.base import WarpBackend


@dataclass
class TrackSummary:
    out: Path
    frames: int
    found: int
    seconds: float
    interrupted: bool


def track_video(video_path, active: ActiveModel, model: CandideModel, backend: WarpBackend, out,
                overlay: bool = False, max_frames: int | None = None, fps: float | None = None,
                tracker=None, progress: bool = True) -> TrackSummary:
    """Track ``video_path`` and write the outputs of :mod:`glaam.outputs.files` into ``out``.

    Ctrl-C stops the loop; the files then hold the frames done.
    """
    from tqdm import tqdm

    from glaam.io.video import open_video
    from glaam.outputs.files import TrackOutputs
    from glaam.tracking.result import TrackInfo
    from glaam.tracking.tracker import Tracker

    active.require_action_units(model)
    if max_frames is not None and max_frames < 1:
        raise GlaamError("--max-frames must be >= 1")
    video = open_video(video_path, fps=fps)
    tracker = tracker or Tracker(model, active, backend)
    info = TrackInfo(video=str(video_path), fps=video.fps, frame_size=video.frame_size,
                     mode=active.mode, backend=backend.name, action_units=tuple(active.action_units))
    total = video.n_frames if max_frames is None else min(max_frames, video.n_frames or max_frames)
    found = frames = 0
    interrupted = False
    t0 = time.perf_counter()
    with video, TrackOutputs(Path(out), info, model, overlay=overlay) as outputs, \
            tqdm(total=total, unit="frame", desc=Path(video_path).name, file=sys.stderr,
                 disable=None if progress else True) as bar:
        try:
            for index, timestamp, frame in video:
                if max_frames is not None and index >= max_frames:
                    break
                result = tracker.process(frame, index, timestamp)
                result.ms_decode = video.last_decode_ms
                outputs.write(frame, result)
                frames += 1
                found += result.success
                bar.update()
                if index % 10 == 0:
                    bar.set_postfix(found=f"{found}/{frames}", it=result.iterations)
        except KeyboardInterrupt:
            interrupted = True  # the outputs close with the frames done
    return TrackSummary(Path(out), frames, found, time.perf_counter() - t0, interrupted)
