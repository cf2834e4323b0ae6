"""Training faces: an image and the model parameters that fit the face in it.

Sources (:func:`collect_faces`): adaptation files (``*.adaptation.json``),
photos with 68-point landmarks (fitted on the fly with
:func:`glaam.adapt.fit.fit_landmarks`), and synthetic sequence folders
written by ``glaam synth`` (every ``stride``-th frame with its truth).
Faces are produced lazily so a large set never sits in memory at once.

Convention: ``image`` ``uint8`` gray ``(H, W)`` or RGB ``(H, W, 3)``;
``params`` ``(6 + k,)`` and ``shape_levels`` ``(n_shape_units,)`` as in
:mod:`glaam.candide.pose`, in that image's pixels.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from glaam.adapt.fit import fit_landmarks
from glaam.adapt.landmarks import find_faces, read_landmarks
from glaam.candide.adaptation import load_adaptation
from glaam.candide.model import CandideModel
from glaam.candide.pose import resample_params
from glaam.errors import GlaamError
from glaam.io.images import read_image, to_mode
from glaam.warp.window import WORKING_SCALE


@dataclass
class TrainingFace:
    name: str
    image: np.ndarray
    params: np.ndarray
    shape_levels: np.ndarray


@dataclass
class FaceSource:
    """A lazily loaded face: ``load(mode)`` gives the :class:`TrainingFace`."""

    name: str
    loader: object  # callable(mode) -> TrainingFace
    kind: str

    def load(self, mode: str) -> TrainingFace:
        return self.loader(mode)


@dataclass
class Collection:
    sources: list[FaceSource] = field(default_factory=list)
    skipped: list[tuple[str, str]] = field(default_factory=list)  # (name, reason)


def mirror_face(model: CandideModel, face: TrainingFace) -> TrainingFace:
    """The horizontally mirrored image with the mirrored parameters.

    Mirroring ``x -> -x`` in model space conjugates the rotation: ``ry`` and
    ``rz`` change sign; ``tx`` reflects about the image's centre line.  The
    six action units are symmetric, as are all shape units but those whose
    displacements are antisymmetric (e.g. "Eyes vertical difference"), which
    change sign.
    """
    w = face.image.shape[1]
    p = face.params.copy()
    p[1], p[2] = -p[1], -p[2]
    p[3] = w - 1 - p[3]
    su = face.shape_levels * shape_unit_parity(model)
    return TrainingFace(face.name + "~mirror", np.ascontiguousarray(face.image[:, ::-1]), p, su)


def mirror_partners(model: CandideModel) -> np.ndarray:
    """For each vertex, the vertex at its mirror position ``(-x, y, z)``, ``(n,)``.

    Midline vertices are their own partners.  Where several vertices share
    the mirror position (the closed lips' upper and lower inner corners) the
    partner is the one moved alike in y and z by the animation and shape
    units, which mirroring leaves unchanged.
    """
    s = model.standard_shape
    units = model.wireframe.animation_units + model.wireframe.shape_units
    motion_yz = np.stack([u.dense(model.n_vertices)[:, 1:] for u in units], -1)  # (n, 2, units)
    partner = np.arange(len(s))
    for i in np.flatnonzero(s[:, 0] != 0.0):
        dist = np.linalg.norm(s - s[i] * [-1.0, 1.0, 1.0], axis=1)
        cands = np.flatnonzero(dist <= dist.min() + 1e-9)
        mismatch = [np.abs(motion_yz[j] - motion_yz[i]).sum() for j in cands]
        partner[i] = cands[int(np.argmin(mismatch))]
    return partner


@functools.lru_cache(maxsize=8)
def shape_unit_parity(model: CandideModel) -> np.ndarray:
    """+1 for a mirror-symmetric shape unit, -1 for an antisymmetric one, ``(n_su,)``."""
    partner = mirror_partners(model)
    out = np.ones(model.n_shape_units)
    for i in range(model.n_shape_units):
        d = model.shape_basis[:, :, i]
        mirrored = d[partner] * [-1.0, 1.0, 1.0]
        if np.allclose(mirrored, -d, atol=1e-9) and np.abs(d).max() > 0:
            out[i] = -1.0
    return out


def _from_adaptation(model: CandideModel, path: Path) -> FaceSource:
    def load(mode: str) -> TrainingFace:
        a = load_adaptation(path)
        p = a.params(model)
        if a.image.startswith("skimage:"):
            from glaam.synth.sequence import load_face_image  # the synthesiser, only for its faces

            image = to_mode(load_face_image(a.image), mode, order="rgb")
        else:
            # the working window shrinks large faces anyway: decode them reduced
            n = reduction_for(p[5])
            image = read_image(a.image_path(), mode, reduce=n)
            p = resample_params(p, 1.0 / n)
        return TrainingFace(path.stem, image, p, a.shape_levels(model))

    return FaceSource(path.name, load, "adaptation")


def reduction_for(scale: float) -> int:
    """The largest of 1, 2, 4, 8 that keeps a face of ``scale`` at or above the working scale."""
    n = 1
    while n < 8 and scale / (2 * n) >= WORKING_SCALE:
        n *= 2
    return n


def _from_landmarks(model: CandideModel, image: Path, landmarks: Path) -> FaceSource:
    def load(mode: str) -> TrainingFace:
        fit = fit_landmarks(model, read_landmarks(landmarks))
        if not fit.success:
            raise GlaamError(f"landmark fit failed: {fit.reason}")
        n = reduction_for(fit.params[5])
        img = read_image(image, mode, reduce=n)
        p = resample_params(fit.params, 1.0 / n)
        h, w = img.shape[:2]
        if not (0 <= p[3] < w and 0 <= p[4] < h):
            raise GlaamError("the fitted face centre lies outside the image")
        return TrainingFace(landmarks.stem, img, p, fit.shape_levels)

    return FaceSource(landmarks.name, load, "landmarks")


def _from_sequence(model: CandideModel, folder: Path, stride: int) -> list[FaceSource]:
    from glaam.synth.sequence import load_sequence, read_video  # not imported by a tracking command

    seq = load_sequence(folder)
    keys = ["rx", "ry", "rz", "tx", "ty", "scale"] + [f"au_{k}" for k in model.action_unit_keys]
    if seq.keys != keys:
        raise GlaamError(f"{folder}: truth columns {seq.keys} do not match the model's {keys}")
    su_map = seq.meta.get("shape_units", {})
    su = np.array([float(su_map.get(k, 0.0)) for k in model.shape_unit_keys])
    wanted = set(range(0, len(seq.frames), stride))
    cache: dict[str, dict[int, np.ndarray]] = {}

    def frames(mode: str) -> dict[int, np.ndarray]:
        # one decode of the video per mode, keeping only the frames used
        if mode not in cache:
            cache.clear()
            cache[mode] = {i: to_mode(f, mode, order="rgb")
                           for i, f in enumerate(read_video(seq.video_path, rgb=True)) if i in wanted}
        return cache[mode]

    def source(i: int) -> FaceSource:
        def load(mode: str) -> TrainingFace:
            got = frames(mode)
            if i not in got:
                raise GlaamError(f"{seq.video_path}: frame {i} could not be decoded")
            return TrainingFace(f"{folder.name}#{i}", got[i], seq.params[i].copy(), su.copy())

        return FaceSource(f"{folder.name}#{i}", load, "synthetic")

    return [source(i) for i in sorted(wanted)]


def collect_faces(model: CandideModel, inputs, stride: int = 5) -> Collection:
    """Every training face found in ``inputs`` (files and folders), lazily.

    A folder holding ``sequence.json`` is a synthetic sequence; a folder or
    file of ``*.adaptation.json`` gives adaptations; anything else is searched
    for images with landmarks.  Landmark files without their image are
    reported in ``skipped``; no face at all raises :class:`GlaamError`.
    """
    out = Collection()
    landmark_inputs = []
    for raw in inputs:
        path = Path(raw)
        if not path.exists():
            raise GlaamError(f"training input not found: {path}")
        if path.is_dir() and (path / "sequence.json").is_file():
            out.sources += _from_sequence(model, path, stride)
        elif path.is_file() and path.name.endswith(".adaptation.json"):
            out.sources.append(_from_adaptation(model, path))
        elif path.is_dir() and any(path.glob("*.adaptation.json")):
            out.sources += [_from_adaptation(model, p) for p in sorted(path.glob("*.adaptation.json"))]
        else:
            landmark_inputs.append(path)
    if landmark_inputs:
        listing = find_faces(landmark_inputs)
        out.sources += [_from_landmarks(model, img, lm) for img, lm in listing.faces]
        out.skipped += [(str(lm), why) for lm, why in listing.skipped]
    if not out.sources:
        raise GlaamError("no training faces found in " + ", ".join(map(str, inputs)))
    return out


def sequence_meta(folder: Path) -> dict:
    try:
        return json.loads((Path(folder) / "sequence.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
