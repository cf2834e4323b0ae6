"""MPEG-4 Face Animation Parameters (FAPs) from CANDIDE-3, and the FAP file.

Convention (FAP units, FAPUs):
    Computed from the *neutral* standard shape (or a given neutral person
    shape) with the vertices of the CANDIDE-3 report's Table 2, each divided
    by 1024, in CANDIDE model units per FAP value:
    ``MW = 31.x - 64.x`` (outer lip corners, FFP 8.3 - 8.4);
    ``MNS = 6.y - 87.y`` (nose bottom FFP 9.15 to inner upper lip FFP 2.2);
    ``ENS = pupil.y - 6.y``; ``ES = lpupil.x - rpupil.x``;
    ``IRISD = 73.y - 74.y`` (the height of the right iris square).
    ``lpupil`` is the mean of vertices 67, 68, 71, 72 and ``rpupil`` of 69,
    70, 73, 74 (Appendix B, FFP 3.5 / 3.6; Section 6.2's text lists
    "68, 69, 71, 72" for the left pupil, a typo: 69 is a right iris vertex).
    Table 2 writes ES as ``rpupil.x - lpupil.x``; in CANDIDE's axes (x to the
    face's left) that is negative, so glaam takes the positive distance.
    ``AU`` is the angle unit, 1e-5 rad.

Convention (FAP animation units of the wfm file):
    A FAP value ``v`` (an integer) moves each vertex ``i`` of its unit by
    ``v * FAPU * d_i``, with ``FAPU`` the unit's FAPU above (already /1024)
    and ``d_i`` the displacement in the file.  The displacements are unit
    directions (|d| <= 1), so the file's numbers only make sense this way,
    and the checks agree with MPEG-4: ``open_jaw = 1024`` lowers the chin by
    exactly one mouth-nose separation; ``close_t_l_eyelid + close_b_l_eyelid
    = 1024`` (the standard's "eye closed") brings the eyelid vertices 21, 22
    together to within 4 % of their gap.  Positive directions follow the
    standard (open_jaw down, stretch_l_cornerlip to the face's left ...).
    As in CANDIDE-3, each FAP moves only its own vertices, relative to the
    neutral face: open_jaw moves the chin (10, 32, 65), and a dropped jaw's
    lower lip is carried by raise_b_midlip etc.  A player that also drags
    the lower lip with open_jaw will show the mouth opened somewhat wider.

Convention (head rotation, FAPs 48-50, units of 1e-5 rad):
    ``head_pitch = rx``, ``head_yaw = ry``, ``head_roll = rz`` (all +).
    MPEG-4 Table C-1 defines positive pitch as down, yaw as to the face's
    left and roll as to the face's right.  glaam's pose
    (:mod:`glaam.candide.pose`): positive ``rx`` tips the top of the head
    towards the camera (a nod down); positive ``ry`` turns the nose to the
    viewer's right, which is the face's left; positive ``rz`` rolls the face
    counter-clockwise as the viewer sees it, so the top of the head goes to
    the face's right.  The wfm's eyeball FAPs (yaw_l_eyeball +x, pitch
    down -y) use the same senses.  The three angles are the Euler angles of
    ``R = Rz(roll) Ry(yaw) Rx(pitch)``, exact for one-axis rotations.

Convention (FAP file, text, as read by MPEG-4 players such as Xface):
    Line 1 ``2.1 NAME FPS NFRAMES``, in UTF-8 (see :class:`FapWriter` for
    ``NAME``); every other line is ASCII.  Then per frame a mask line of 68
    space-separated 0/1 flags (FAP 1 first) and a line ``FRAME v v ...``
    with one integer per set flag, in FAP order.  ``FRAME`` counts the
    frames in the file from 0.  Frames where the tracker failed get an
    all-zero mask and a line with only the frame number: a player then
    holds the last face.  ``#`` lines are comments.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from glaam.candide.model import CandideModel, unit_key
from glaam.errors import GlaamError
from glaam.io.atomic import atomic_path

N_FAPS = 68
ANGLE_UNIT = 1e-5  # radians per head-rotation FAP unit
HEAD_FAPS = (48, 49, 50)  # pitch, yaw, roll
#: The mouth, jaw, eyebrow and outer-lip FAPs the tracked action units drive.
TRACKED_FAPS = tuple(range(3, 19)) + tuple(range(31, 39)) + tuple(range(51, 61))

# Table 2 of the CANDIDE-3 report (vertex indices, not numbers from the wfm).
_LEFT_PUPIL = (67, 68, 71, 72)
_RIGHT_PUPIL = (69, 70, 73, 74)
FAPU_NAMES = ("MNS", "MW", "ENS", "ES", "IRISD")


def fap_units(model: CandideModel, neutral: np.ndarray | None = None) -> dict[str, float]:
    """The FAPUs (model units per FAP value, i.e. distance / 1024) and ``AU``.

    ``neutral`` ``(n, 3)`` defaults to the standard shape; pass a person's
    neutral shape to measure the FAPs relative to that face.
    """
    s = model.standard_shape if neutral is None else np.asarray(neutral, float)
    lpupil = s[list(_LEFT_PUPIL)].mean(axis=0)
    rpupil = s[list(_RIGHT_PUPIL)].mean(axis=0)
    pupil_y = (lpupil[1] + rpupil[1]) / 2
    dist = {
        "MNS": s[6, 1] - s[87, 1],
        "MW": s[31, 0] - s[64, 0],
        "ENS": pupil_y - s[6, 1],
        "ES": lpupil[0] - rpupil[0],
        "IRISD": s[73, 1] - s[74, 1],
    }
    bad = [k for k, v in dist.items() if not v > 0]
    if bad:
        raise GlaamError(f"{model.wireframe.source}: FAP units {', '.join(bad)} not positive in the neutral shape")
    out = {k: float(v) / 1024.0 for k, v in dist.items()}
    out["AU"] = ANGLE_UNIT
    return out


def fap_animation_units(model: CandideModel) -> dict:
    """``{fap_number: Deformation}`` for the wfm's units named ``FAP n ...``."""
    out = {}
    for unit in model.wireframe.animation_units:
        m = re.match(r"fap(\d+)_", unit_key(unit.name))
        if m:
            out[int(m.group(1))] = unit
    return out


def fap_deformation(model: CandideModel, values: dict, units: dict | None = None) -> np.ndarray:
    """Vertex displacements ``(n, 3)`` model units of FAP ``values`` (decoder side).

    Only FAPs with a wfm unit and a length FAPU contribute (not 48-50).
    """
    units = fap_units(model) if units is None else units
    out = np.zeros((model.n_vertices, 3))
    defs = fap_animation_units(model)
    for fap, v in values.items():
        d = defs.get(fap)
        if d is not None and d.fapu in FAPU_NAMES:
            np.add.at(out, d.indices, float(v) * units[d.fapu] * d.displacements)
    return out


def head_faps(angles) -> dict[int, int]:
    """``{48: pitch, 49: yaw, 50: roll}`` in 1e-5 rad from ``(rx, ry, rz)`` radians."""
    return {f: int(round(float(a) / ANGLE_UNIT)) for f, a in zip(HEAD_FAPS, angles)}


def head_angles(values: dict) -> np.ndarray:
    """``(rx, ry, rz)`` radians from FAPs 48-50 (missing ones read as 0)."""
    return np.array([values.get(f, 0) * ANGLE_UNIT for f in HEAD_FAPS], float)


class AuToFap:
    """Least-squares map from action-unit levels to FAP values.

    Convention: ``matrix`` ``(len(faps), k)`` FAP values per unit level of
    the model's ``k`` action units, ``faps`` the FAP numbers it produces
    (those of ``candidates`` the wfm implements and the tracked units move
    at all); ``vertices`` the FAP-affected vertices the fit uses.  For
    ``sigma``, the FAP values minimise ``|B f - (S sigma)[vertices]|`` where
    column ``j`` of ``B`` is FAP ``j``'s displacement per value (FAPU x
    direction); the pseudo-inverse is computed once here.
    """

    def __init__(self, model: CandideModel, candidates=TRACKED_FAPS, neutral=None):
        self.model = model
        self.units = fap_units(model, neutral)
        defs = fap_animation_units(model)
        faps = [f for f in candidates if f in defs and defs[f].fapu in FAPU_NAMES]
        n = model.n_vertices
        self.vertices = np.array(sorted({int(i) for f in faps for i in defs[f].indices}), dtype=np.int64)
        m = len(self.vertices)
        if faps:
            B = np.stack(
                [self.units[defs[f].fapu] * defs[f].dense(n)[self.vertices].ravel() for f in faps], axis=1
            )
            S = model.action_basis[self.vertices].reshape(3 * m, -1)
            A = np.linalg.pinv(B) @ S
        else:
            A = np.zeros((0, model.n_action_units))
        # Dropping FAPs the units never move (their optimal value is always 0)
        # leaves the others' least-squares values unchanged.
        keep = np.abs(A).max(axis=1, initial=0.0) > 1e-3 if A.size else np.zeros(len(faps), bool)
        self.faps = tuple(f for f, k in zip(faps, keep) if k)
        self.matrix = A[keep]
        # the mapped FAPs then the head's, and the order that sorts them (fap_rows' columns)
        self._order = np.argsort(self.faps + HEAD_FAPS, kind="stable")
        self._mask_faps = tuple(np.array(self.faps + HEAD_FAPS, int)[self._order].tolist())

    @property
    def n_action_units(self) -> int:
        return self.model.n_action_units

    def fap_floats(self, sigma) -> np.ndarray:
        """Unrounded FAP values ``(len(faps),)`` for action-unit levels ``sigma``."""
        sigma = np.asarray(sigma, float)
        if sigma.shape != (self.n_action_units,):
            raise ValueError(f"expected {self.n_action_units} action-unit levels, got shape {sigma.shape}")
        return self.matrix @ sigma

    def fap_values(self, params) -> dict[int, int]:
        """``{fap: int}``: the mapped FAPs and head pitch/yaw/roll from ``params``.

        ``params`` ``(6 + k,)`` as :mod:`glaam.candide.pose`.
        """
        p = np.asarray(params, float)
        k = self.n_action_units
        if p.shape != (6 + k,):
            raise ValueError(f"expected {6 + k} parameters, got shape {p.shape}")
        return dict(zip(self.mask_faps(), self.fap_rows(p[None])[0].tolist()))

    def fap_rows(self, params) -> np.ndarray:
        """:meth:`fap_values` of many frames at once, one row each.

        Convention: ``params`` ``(M, 6 + k)`` as :mod:`glaam.candide.pose`;
        returns ``(M, F)`` ``int64``, the columns the FAPs of :meth:`mask_faps`
        in its order (head rotations as :func:`head_faps` rounds them).
        """
        p = np.asarray(params, float)
        k = self.n_action_units
        if p.ndim != 2 or p.shape[1] != 6 + k:
            raise ValueError(f"expected (M, {6 + k}) parameters, got shape {p.shape}")
        floats = np.concatenate([p[:, 6:] @ self.matrix.T, p[:, :3] / ANGLE_UNIT], axis=1)
        return np.rint(floats[:, self._order]).astype(np.int64)

    def mask_faps(self) -> tuple[int, ...]:
        """The FAPs :meth:`fap_values` sets, sorted."""
        return self._mask_faps


# -- the ASCII FAP file ------------------------------------------------------


@dataclass(frozen=True)
class FapHeader:
    version: str
    name: str
    fps: float
    n_frames: int


def header_name(name) -> str:
    """``name`` as the FAP header's ``NAME`` token (see :class:`FapWriter`): UTF-8
    text, whitespace replaced by ``_``, undecodable file-name bytes as ``\\xNN``."""
    text = os.fsencode(str(name)).decode("utf-8", errors="backslashreplace")
    return re.sub(r"\s+", "_", text.strip()) or "glaam"


class FapWriter:
    """Writes a FAP file; the file appears complete at :meth:`close`.

    Frames go to a hidden temporary body file beside ``path`` as they come
    (constant memory); ``close`` writes the header with the number of frames
    actually written, appends the body and renames onto ``path``.  A frame
    counts once its text is written in full, so an interruption inside
    :meth:`write` never leaves half a frame.

    The header's ``NAME`` (usually the video's file name without its
    extension) is written in UTF-8 as the OS gave it, whitespace replaced by
    ``_``; bytes of a file name that are not valid UTF-8 (which Python keeps
    as surrogate escapes) are written as ``\\xNN`` escapes, so the header is
    always valid UTF-8.  The header is ASCII whenever the name is.
    """

    def __init__(self, path, name: str, fps: float):
        self.path = Path(path)
        self.name = header_name(name)
        self.fps = float(fps)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".body", dir=self.path.parent)
        self._body_path = Path(tmp)
        self._body = os.fdopen(fd, "w+b")
        self._state = (0, 0)  # (frames, bytes) committed: one assignment, so interrupt-safe
        self._masks: dict[tuple, str] = {}
        self.closed = False

    @property
    def n_frames(self) -> int:
        return self._state[0]

    @property
    def state(self) -> tuple[int, int]:
        """The committed ``(frames, bytes)``; see :meth:`restore`."""
        return self._state

    def restore(self, state: tuple[int, int]) -> None:
        """Forget frames written after ``state`` (taken from :attr:`state`)."""
        if state[0] > self._state[0]:
            raise ValueError("cannot restore a later state")
        self._state = state

    def _mask(self, keys: tuple) -> str:
        line = self._masks.get(keys)
        if line is None:
            flags = ["0"] * N_FAPS
            for f in keys:
                if not 3 <= f <= N_FAPS:
                    raise ValueError(f"FAP {f}: only low-level FAPs 3..68 can be written")
                flags[f - 1] = "1"
            line = self._masks[keys] = " ".join(flags)
        return line

    def write(self, values: dict | None) -> None:
        """Append one frame: ``{fap: value}`` (rounded to integers), or ``None``/``{}`` for no data."""
        items = sorted(values.items()) if values else []
        self.write_rows(tuple(f for f, _ in items), [[v if type(v) is int else int(round(v)) for _, v in items]])

    def write_rows(self, faps: tuple, rows) -> None:
        """Append frames that set the same FAPs: one list of integers per frame, or ``None`` for no data.

        ``faps``: the FAP numbers, ascending; each row their values in that
        order.  The frames count together, once all of their text is written.
        """
        if self.closed:
            raise ValueError("FapWriter is closed")
        n, pos = self._state
        mask, empty = self._mask(tuple(faps)), self._mask(())
        data = "".join(f"{empty}\n{n + i}\n" if values is None else
                       f"{mask}\n{' '.join([str(n + i), *map(str, values)])}\n"
                       for i, values in enumerate(rows)).encode("ascii")
        if self._body.tell() != pos:  # frames after a restore(): overwrite the dropped ones
            self._body.seek(pos)
            self._body.truncate()
        self._body.write(data)
        self._state = (n + len(rows), pos + len(data))

    def close(self) -> None:
        """Write ``path`` (header + the committed frames) and remove the temporary body."""
        if self.closed:
            return
        self.closed = True
        n, pos = self._state
        try:
            self._body.flush()
            self._body.truncate(pos)
            self._body.seek(0)
            with atomic_path(self.path) as tmp, open(tmp, "wb") as out:
                out.write(f"2.1 {self.name} {self.fps:g} {n}\n".encode("utf-8"))
                shutil.copyfileobj(self._body, out)
        finally:
            self._body.close()
            self._body_path.unlink(missing_ok=True)

    def discard(self) -> None:
        """Drop everything: remove the temporary body, leave ``path`` untouched."""
        if not self.closed:
            self.closed = True
            self._body.close()
            self._body_path.unlink(missing_ok=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def _int_or_float(tok: str, where: str):
    try:
        return int(tok)
    except ValueError:
        pass
    try:
        return float(tok)
    except ValueError:
        raise GlaamError(f"{where}: expected a number, found {tok!r}") from None


def read_fap(path) -> tuple[FapHeader, list[tuple[int, dict]]]:
    """Parse an ASCII FAP file: ``(header, [(frame, {fap: value}), ...])``.

    Values are ints (floats where the file has them); FAP 1 (viseme, 4
    numbers) and FAP 2 (expression, 6 numbers) give tuples.  The frame list
    is what the file holds, which a truncated file may make shorter than
    ``header.n_frames``.  Malformed lines raise :class:`GlaamError` naming
    the line.
    """
    path = Path(path)
    if not path.is_file():
        raise GlaamError(f"FAP file not found: {path}")
    rows = []
    with open(path, encoding="utf-8", errors="replace") as f:
        for lineno, line in enumerate(f, 1):
            line = line.strip()
            if line and not line.startswith("#"):
                rows.append((lineno, line.split()))
    if not rows:
        raise GlaamError(f"{path}: empty FAP file")
    lineno, tok = rows[0]
    where = f"{path}:{lineno}"
    if len(tok) < 4:
        raise GlaamError(f"{where}: expected the header 'VERSION NAME FPS NFRAMES'")
    try:
        header = FapHeader(tok[0], " ".join(tok[1:-2]), float(tok[-2]), int(tok[-1]))
    except ValueError:
        raise GlaamError(f"{where}: expected the header 'VERSION NAME FPS NFRAMES'") from None
    frames = []
    body = rows[1:]
    if len(body) % 2:
        raise GlaamError(f"{path}:{body[-1][0]}: mask line without its values line")
    for (mline, mask), (vline, vals) in zip(body[0::2], body[1::2]):
        if len(mask) != N_FAPS or any(t not in ("0", "1") for t in mask):
            raise GlaamError(f"{path}:{mline}: expected a mask of {N_FAPS} 0/1 flags")
        on = [i + 1 for i, t in enumerate(mask) if t == "1"]
        want = 1 + sum(4 if f == 1 else 6 if f == 2 else 1 for f in on)
        if len(vals) != want:
            raise GlaamError(f"{path}:{vline}: expected the frame number and {want - 1} values, found {len(vals)} numbers")
        w = f"{path}:{vline}"
        nums = [_int_or_float(t, w) for t in vals]
        if not isinstance(nums[0], int):
            raise GlaamError(f"{w}: frame number must be an integer")
        values, j = {}, 1
        for fap in on:
            width = 4 if fap == 1 else 6 if fap == 2 else 1
            values[fap] = tuple(nums[j : j + width]) if width > 1 else nums[j]
            j += width
        frames.append((nums[0], values))
    return header, frames
