"""Tracking a whole video into an output folder: the loop behind ``glaam track``."""

from __future__ import annotations

import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from glaam.activemodel import ActiveModel
from glaam.candide.model import CandideModel
from glaam.errors import GlaamError
from glaam.io import signals
from glaam.warp.base import WarpBackend


@dataclass
class TrackSummary:
    out: Path
    frames: int
    found: int
    seconds: float
    interrupted: bool
    status: str = "complete"  # as in timing.json (glaam.track.outputs)
    signum: int | None = None  # the stop signal of an interrupted run


def ended_early(frames: int, declared: int | None, exact: bool) -> bool:
    """Whether a video that gave ``frames`` frames ended before its ``declared`` count.

    An exact count (an image folder) must be met; a video file's count is
    an estimate (MPEG program streams may be off by a few frames), so it
    may fall short by 2 frames or 1 %, whichever is more.
    """
    if not declared:
        return False
    slack = 0 if exact else max(2, round(0.01 * declared))
    return frames < declared - slack


def track_video(video_path, active: ActiveModel, model: CandideModel, backend: WarpBackend, out,
                overlay: bool = False, max_frames: int | None = None, fps: float | None = None,
                tracker=None, progress: bool = True) -> TrackSummary:
    """Track ``video_path`` and write the outputs of :mod:`glaam.track.outputs` into ``out``.

    A stop signal (Ctrl-C, SIGTERM, SIGHUP; :mod:`glaam.io.signals`) ends
    the loop after the frame it arrives in; the files then hold the frames
    done and ``timing.json`` says ``interrupted``.  A video that ends before
    its declared frame count is tracked as far as it goes, with the status
    ``input ended early at frame N of M``.  Bad input found mid-run (an
    image of another size in a folder) closes the outputs with the frames
    done and the status ``failed: <reason>``, then raises
    :class:`GlaamError` saying so.
    """
    from tqdm import tqdm

    from glaam.io.video import open_video
    from glaam.track.outputs import TrackOutputs
    from glaam.track.result import TrackInfo
    from glaam.track.tracker import Tracker

    active.require_action_units(model)
    if max_frames is not None and max_frames < 1:
        raise GlaamError("--max-frames must be >= 1")
    video = open_video(video_path, fps=fps)
    tracker = tracker or Tracker(model, active, backend)
    info = TrackInfo(video=str(video_path), fps=video.fps, frame_size=video.frame_size,
                     mode=active.mode, backend=backend.name, action_units=tuple(active.action_units))
    total = video.n_frames if max_frames is None else min(max_frames, video.n_frames or max_frames)
    found = frames = 0
    status, signum = "complete", None
    t0 = time.perf_counter()
    with signals.deferred(drop_late=True) as stop, video, \
            TrackOutputs(Path(out), info, model, overlay=overlay) as outputs, \
            tqdm(total=total, unit="frame", desc=Path(video_path).name, file=sys.stderr,
                 disable=None if progress else True) as bar:
        reached_max = False
        try:
            for index, timestamp, frame in video:
                if max_frames is not None and index >= max_frames:
                    reached_max = True
                    break
                result = tracker.process(frame, index, timestamp)
                result.ms_decode = video.last_decode_ms
                outputs.write(frame, result)
                frames += 1
                found += result.success
                bar.update()
                if index % 10 == 0:
                    bar.set_postfix(found=f"{found}/{frames}", it=result.iterations)
                if stop:  # a stop signal: this frame is done, the outputs close with it
                    break
        except KeyboardInterrupt as exc:  # raised, not deferred: no handler (not the main thread)
            signum = getattr(exc, "signum", signal.SIGINT)
        signum = stop.take() or signum
        if signum is not None:
            status = "interrupted"
        elif not reached_max and video.n_frames and ended_early(frames, total, video.n_frames_exact):
            status = f"input ended early at frame {frames} of {video.n_frames}"
        outputs.close(status, signum)
    return TrackSummary(Path(out), frames, found, time.perf_counter() - t0, signum is not None, status, signum)
