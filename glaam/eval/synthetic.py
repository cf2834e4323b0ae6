"""Accuracy of a track against the ground truth of a synthetic sequence.

Convention: the track folder as ``glaam track`` writes it (``params.csv``,
``landmarks.csv``), the sequence folder as ``glaam synth`` writes it
(``truth.csv``, ``truth_landmarks.csv``); vertex errors in frame pixels,
action-unit errors in AU levels, angles in degrees.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from glaam.errors import GlaamError
from glaam.eval.reference import load_track
from glaam.numerics import median
from glaam.synth.sequence import load_sequence


def _params_table(path: Path) -> tuple[list[str], np.ndarray]:
    try:
        with open(path, encoding="utf-8") as f:
            header = f.readline().strip().split(",")
            rows = [[float(v) if v else np.nan for v in line.rstrip("\n").split(",")] for line in f if line.strip()]
    except OSError as exc:
        raise GlaamError(f"cannot read {path}: {exc.strerror}") from None
    except ValueError as exc:
        raise GlaamError(f"{path}: malformed CSV ({exc})") from None
    return header, np.array(rows, float).reshape(-1, len(header))


def evaluate_synthetic(track_dir, sequence_dir) -> dict:
    """Vertex error, AU RMSE, pose error and lost frames of a track of a synthetic sequence.

    ``median_vertex_error_px``: the median over all (frame, vertex) pairs of
    the distance between tracked and true vertex; lost frames count as lost,
    not in the error statistics.  ``au_rmse``: per action unit and overall,
    over the frames tracked.
    """
    seq = load_sequence(sequence_dir)
    track = load_track(track_dir)
    header, params = _params_table(Path(track_dir) / "params.csv")
    frames = params[:, header.index("frame")].astype(int)
    success = params[:, header.index("success")] > 0
    if len(frames) != len(seq.frames) or not np.array_equal(frames, seq.frames):
        raise GlaamError(f"{track_dir}: {len(frames)} tracked frames, the sequence has {len(seq.frames)}")
    if not np.array_equal(track.frames, frames):
        raise GlaamError(f"{track_dir}: landmarks.csv and params.csv list different frames")
    dist = np.linalg.norm(track.landmarks[success] - seq.landmarks[frames[success]], axis=-1)
    au_cols = [c for c in header if c.startswith("au_")]
    au_track = params[success][:, [header.index(c) for c in au_cols]]
    au_true = seq.params[success][:, 6:6 + len(au_cols)]
    au_rmse = np.sqrt(np.mean((au_track - au_true) ** 2, axis=0)) if success.any() else np.full(len(au_cols), np.nan)
    pose_cols = ["pose_Rx", "pose_Ry", "pose_Rz"]
    rot_err = np.degrees(np.abs(params[success][:, [header.index(c) for c in pose_cols]] - seq.params[success][:, :3]))
    return {
        "frames": int(len(frames)),
        "lost": int((~success).sum()),
        "median_vertex_error_px": float(median(dist)) if dist.size else float("nan"),
        "p95_vertex_error_px": float(np.percentile(dist, 95)) if dist.size else float("nan"),
        "au_rmse": {c[3:]: float(v) for c, v in zip(au_cols, au_rmse)},
        "au_rmse_all": float(np.sqrt(np.mean((au_track - au_true) ** 2))) if success.any() else float("nan"),
        "rotation_mae_deg": dict(zip(("rx", "ry", "rz"), rot_err.mean(axis=0).round(4).tolist()))
        if success.any() else {},
    }
