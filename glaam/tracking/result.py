"""What the tracker reports for each frame.

Convention: ``params`` ``(6 + k,)`` in frame pixels as
:mod:`glaam.candide.pose` (radians; tx, ty pixels of the model origin,
origin top-left; scale pixels per model unit; action-unit levels);
``landmarks`` ``(n_vertices, 2)`` the projected CANDIDE-3 vertices in frame
pixels; timings in milliseconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class FrameResult:
    index: int
    timestamp: float  # seconds from the start of the video
    success: bool  # the model sits on a face: a plausible fit, face-like texture, confirmed by the detector
    reinit: bool  # this frame started from the detector rather than the previous frame
    iterations: int  # residual evaluations (warp + residual + dp) spent on this frame
    error: float  # final |r|^2 / D, normalised units
    params: np.ndarray | None  # None when no face was found
    landmarks: np.ndarray | None
    ms_warp: float = 0.0  # warping: sample positions from p, sampling, readback
    ms_delta_p: float = 0.0  # residual, error and dp = U r
    ms_window: float = 0.0  # working windows: the face's extent, crop, convert, shrink, upload
    ms_search: float = 0.0  # the whole frame's work, excluding decode, detection and verification
    ms_detect: float = 0.0  # the face detector and the starts over its boxes, on frames that re-initialise
    ms_verify: float = 0.0  # the detector's confirmation of a kept track
    ms_decode: float = 0.0
    ms_frame: float = 0.0  # the tracker's whole call for this frame, as the frame loop timed it
    confidence: float = 0.0  # 0..1: 0.5 + half the error's margin under the threshold when success, else 0
    extra: dict = field(default_factory=dict)


@dataclass
class TrackInfo:
    """What the outputs need to know about the run as a whole."""

    video: str
    fps: float
    frame_size: tuple[int, int]  # (width, height)
    mode: str
    backend: str
    action_units: tuple[str, ...]
