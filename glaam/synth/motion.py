"""The default head motion and facial actions of a synthetic sequence.

Why this motion: a tracker test needs every parameter to move, smoothly and
at a realistic speed, and needs the truth to be reproducible.  So each pose
parameter is a sum of two low-frequency sinusoids (0.05-0.3 Hz at 25 fps)
with seeded phases and frequencies, and the action units open and close one
after another.  Everything is a pure function of ``(n_frames, seed, ...)``.

Convention (``p`` as :mod:`glaam.candide.pose`; time ``t = frame / fps``):
    * Rotations ``rx, ry, rz``: ``max_angle * (0.6 sin(2 pi f1 t + phi1) +
      0.4 sin(2 pi f2 t + phi2))``, so ``|angle| <= max_angle`` (20 degrees
      by default), independently per axis.
    * Translation ``tx, ty``: the frame centre plus the same kind of sum,
      with amplitude 80 % of the room left between the largest face
      (``face_radius * scale * 1.2``) and the frame border, so the face
      stays inside.
    * Scale: ``base_scale * (1 + 0.2 * sum)``, i.e. within +-20 %.
    * All of the above are multiplied by a smooth ramp over the first
      second, so frame 0 is the frontal, centred, neutral face (an easy
      initialisation for a tracker) and the motion then builds up.
    * Action units: one at a time, in model order, each for ``au_frames``
      frames (1.6 s): ``level = peak * sin^2(pi * s)`` for ``s`` in [0, 1]
      of its slot, then the next; the cycle repeats.  Peaks (see
      :data:`AU_PEAKS`): ``jaw_drop`` opens to 0.8 and ``upper_lip_raiser``
      to 0.6, never negative (either, negative on its own, pushes one lip
      through the other, which the tracker's lip contact rules out:
      :mod:`glaam.candide.lips`); the others alternate sign on each cycle,
      +0.6 then -0.6.  Every slot is scaled by a seeded factor in [0.6, 1].
"""

from __future__ import annotations

import numpy as np

FPS = 25.0
MAX_ANGLE = np.deg2rad(20.0)
SCALE_RANGE = 0.2
AU_FRAMES = 40
RAMP_FRAMES = 25
#: Peak level per action unit; ``(peak, signed)``: signed units alternate sign.
AU_PEAKS = {"jaw_drop": (0.8, False), "upper_lip_raiser": (0.6, False)}
DEFAULT_AU_PEAK = (0.6, True)


def _wander(rng: np.random.Generator, t: np.ndarray) -> np.ndarray:
    """A smooth signal in [-1, 1]: two sinusoids, 0.05-0.3 Hz, seeded phases."""
    f = rng.uniform([0.05, 0.12], [0.12, 0.3])
    phase = rng.uniform(0, 2 * np.pi, 2)
    return 0.6 * np.sin(2 * np.pi * f[0] * t + phase[0]) + 0.4 * np.sin(2 * np.pi * f[1] * t + phase[1])


def _ramp(n_frames: int, ramp_frames: int) -> np.ndarray:
    """Smoothstep from 0 at frame 0 to 1 at ``ramp_frames``."""
    s = np.clip(np.arange(n_frames) / max(ramp_frames, 1), 0.0, 1.0)
    return s * s * (3 - 2 * s)


def action_levels(n_frames: int, keys, seed: int = 0, au_frames: int = AU_FRAMES) -> np.ndarray:
    """``(n_frames, len(keys))`` action-unit levels, one unit active at a time."""
    keys = tuple(keys)
    sigma = np.zeros((n_frames, len(keys)))
    if not keys:
        return sigma
    rng = np.random.default_rng([seed, 2])
    frame = np.arange(n_frames)
    slot = frame // au_frames
    unit = slot % len(keys)
    cycle = slot // len(keys)
    s = (frame % au_frames + 0.5) / au_frames
    gain = rng.uniform(0.6, 1.0, int(slot.max()) + 1)[slot]
    for k, key in enumerate(keys):
        peak, signed = AU_PEAKS.get(key, DEFAULT_AU_PEAK)
        sign = np.where(signed & (cycle % 2 == 1), -1.0, 1.0)
        on = unit == k
        sigma[on, k] = (sign * peak * gain * np.sin(np.pi * s) ** 2)[on]
    return sigma


def default_motion(n_frames: int, size, base_scale: float, action_unit_keys, seed: int = 0,
                   fps: float = FPS, max_angle: float = MAX_ANGLE, face_radius: float = 1.1) -> np.ndarray:
    """``(n_frames, 6 + k)`` absolute parameters ``p`` per frame.

    ``size = (W, H)`` frame pixels; ``base_scale`` pixels per model unit at
    the mean size; ``face_radius`` the model's half extent in model units
    (CANDIDE-3: about 1.06 up, 0.85 down, 0.61 sideways), used to keep the
    face inside the frame.  See the module docstring for the motion.
    """
    if n_frames < 1:
        raise ValueError("n_frames must be >= 1")
    W, H = size
    t = np.arange(n_frames) / fps
    rng = np.random.default_rng([seed, 1])
    ramp = _ramp(n_frames, RAMP_FRAMES)
    p = np.zeros((n_frames, 6 + len(tuple(action_unit_keys))))
    for axis in range(3):
        p[:, axis] = max_angle * ramp * _wander(rng, t)
    r = face_radius * base_scale * (1 + SCALE_RANGE)
    room_x, room_y = 0.8 * max(W / 2 - r, 0.0), 0.8 * max(H / 2 - r, 0.0)
    p[:, 3] = (W - 1) / 2 + room_x * ramp * _wander(rng, t)
    p[:, 4] = (H - 1) / 2 + room_y * ramp * _wander(rng, t)
    p[:, 5] = base_scale * (1 + SCALE_RANGE * ramp * _wander(rng, t))
    p[:, 6:] = action_levels(n_frames, action_unit_keys, seed)
    return p


def lighting(n_frames: int, gain_end: float = 0.75, offset_end: float = 20.0):
    """``(gain, offset)`` per frame: a slow smoothstep ramp over the sequence,
    from ``(1, 0)`` at frame 0 to ``(gain_end, offset_end)`` at the last frame;
    applied to the face as ``gain * value + offset`` (grey levels)."""
    s = _ramp(n_frames, n_frames - 1)
    return 1 + (gain_end - 1) * s, offset_end * s
