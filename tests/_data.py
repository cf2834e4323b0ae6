"""Test helpers for the real CANDIDE-3 file, read in place (never copied).

The file lives in the shared folder beside the repository; tests that need it
skip with a clear reason when it is missing.  The small scanners here read the
text independently of :mod:`glaam.candide.wfm`, so tests can compare the reader
against what the file literally says.
"""

from __future__ import annotations

import re
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

#: ``<repo>/../shared/assets/candide3.wfm``
CANDIDE_PATH = Path(__file__).resolve().parents[1].parent / "shared" / "assets" / "candide3.wfm"

SKIP_REASON = (
    f"the CANDIDE-3 model file is not at {CANDIDE_PATH} "
    "(it is not distributed with glaam; see glaam.candide.locate)"
)


def candide_path() -> Path:
    """The real file's path, or skip the calling test."""
    if not CANDIDE_PATH.is_file():
        pytest.skip(SKIP_REASON)
    return CANDIDE_PATH


@lru_cache(maxsize=1)
def _raw_bytes(path: str) -> bytes:
    return Path(path).read_bytes()


def candide_bytes() -> bytes:
    """The file's bytes as stored (Latin-1)."""
    return _raw_bytes(str(candide_path()))


def candide_text() -> str:
    """The file's text, decoded as Latin-1 (its encoding)."""
    return candide_bytes().decode("latin-1")


def candide_lines() -> list[str]:
    """The file's lines without line ends; index ``i`` is line ``i + 1``."""
    return candide_text().split("\n")


def data_lines(lines: list[str]) -> list[tuple[int, list[str]]]:
    """``(1-based line number, tokens)`` of every non-blank, non-comment line."""
    out = []
    for i, line in enumerate(lines):
        s = line.strip()
        if s and not s.startswith("#"):
            out.append((i + 1, s.split()))
    return out


def data_line_labels(lines: list[str]) -> list[tuple[int, str]]:
    """What each data line of a well-formed file is, as a keyword the reader's
    error message must contain when that line is missing.

    Returns ``(line number, keyword)`` for every data line, in order.
    """
    rows = data_lines(lines)
    labels: list[tuple[int, str]] = []
    pos = 0

    def take(label: str) -> list[str]:
        nonlocal pos
        lineno, tok = rows[pos]
        labels.append((lineno, label))
        pos += 1
        return tok

    nv = int(take("number of vertices")[0])
    for i in range(nv):
        take(f"of vertex {i}")
    nf = int(take("number of faces")[0])
    for i in range(nf):
        take(f"of face {i}")
    for what in ("animation unit", "shape unit"):
        nu = int(take(f"number of {what}s")[0])
        for k in range(nu):
            n = int(take(f"vertices of {what} {k}")[0])
            for _ in range(n):
                take(f"for {what} {k}")
    for what in ("animation parameters", "shape parameters"):
        n = int(take(f"number of {what}")[0])
        for _ in range(n):
            take(f"in the {what}")
    nt = int(take("number of texture coordinates")[0])
    for _ in range(nt):
        take("texture coordinate")
    if nt:
        take("texture file name")
    for what in ("rotation", "scale", "translation"):
        take(f"global {what}")
    assert pos == len(rows), "the real file has data after its global motion"
    return labels


def unit_block(lines: list[str], name: str) -> tuple[list[str], list[tuple[int, np.ndarray]]]:
    """Independently scan the unit whose name comment is exactly ``# name``.

    Returns the comment lines after the name (e.g. the FAPU tag) and the
    listed ``(vertex, displacement)`` entries, in file order.
    """
    starts = [i for i, line in enumerate(lines) if line.strip() == "# " + name]
    assert len(starts) == 1, f"{name!r} is named {len(starts)} times in the file"
    i = starts[0] + 1
    tags = []
    while lines[i].strip().startswith("#"):
        tags.append(lines[i].strip()[1:].strip())
        i += 1
    count = int(lines[i].split()[0])
    entries = []
    for line in lines[i + 1 : i + 1 + count]:
        v, x, y, z = line.split()
        entries.append((int(v), np.array([float(x), float(y), float(z)])))
    return tags, entries


def summed(entries: list[tuple[int, np.ndarray]]) -> dict[int, np.ndarray]:
    """Per-vertex sum of listed displacements (a vertex may be listed twice)."""
    out: dict[int, np.ndarray] = {}
    for v, d in entries:
        out[v] = out.get(v, np.zeros(3)) + d
    return out


_FAP_NAME = re.compile(r"^#\s*(FAP\s*(\d+)\s+\S+)\s*$")
_TAG = re.compile(r"^#\s*([A-Z]+)\s*$")


def fap_tags(lines: list[str]) -> dict[int, tuple[str, str | None]]:
    """``{FAP number: (name as written, FAPU tag or None)}`` for every FAP unit
    comment followed by a count line or a tag line -- a plain text scan."""
    out: dict[int, tuple[str, str | None]] = {}
    for i, line in enumerate(lines[:-2]):
        m = _FAP_NAME.match(line.strip())
        if not m:
            continue
        nxt = lines[i + 1].strip()
        t = _TAG.match(nxt)
        if t:
            out[int(m.group(2))] = (m.group(1), t.group(1))
        elif nxt and not nxt.startswith("#"):
            out[int(m.group(2))] = (m.group(1), None)
    return out


def same_wireframe(a, b) -> None:
    """Assert two Wireframes hold the same content (the source name aside)."""
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)
    assert a.faces.dtype == b.faces.dtype
    for ua, ub in ((a.animation_units, b.animation_units), (a.shape_units, b.shape_units)):
        assert len(ua) == len(ub)
        for x, y in zip(ua, ub):
            assert (x.name, x.fapu) == (y.name, y.fapu)
            np.testing.assert_array_equal(x.indices, y.indices)
            np.testing.assert_array_equal(x.displacements, y.displacements)
    assert a.animation_parameters == b.animation_parameters
    assert a.shape_parameters == b.shape_parameters
    assert a.texture_coords == b.texture_coords
    assert a.texture_file == b.texture_file
    np.testing.assert_array_equal(a.global_rotation, b.global_rotation)
    np.testing.assert_array_equal(a.global_scale, b.global_scale)
    np.testing.assert_array_equal(a.global_translation, b.global_translation)


def photo_poses(candide, pts, rng, n, off_image=False) -> list[np.ndarray]:
    """``n`` random parameter vectors ``(6 + k,)`` about a photo's annotated face.

    ``pts`` ``(68, 2)`` the photo's landmarks in pixels: the face's centre and
    size come from them; rotations within 0.15 rad, the centre within 5% of the
    size, the scale within 10%, action units in [-0.3, 0.6].  ``off_image``
    moves the face centre near x = 0, so the left part of every texture
    samples outside the photo (invalid).
    """
    centre = pts.mean(axis=0)
    size = np.ptp(pts[:, 0]) / np.ptp(candide.standard_shape[:, 0])
    out = []
    for _ in range(n):
        p = np.zeros(6 + candide.n_action_units)
        p[:3] = rng.uniform(-0.15, 0.15, 3)
        p[3:5] = centre + rng.uniform(-0.05, 0.05, 2) * size
        if off_image:
            p[3] = rng.uniform(-0.1, 0.1) * size
        p[5] = size * rng.uniform(0.9, 1.1)
        p[6:] = rng.uniform(-0.3, 0.6, candide.n_action_units)
        out.append(p)
    return out


def load_photo(shared_dir: Path, name: str):
    """A 300-W photo of the shared data and its 68 points: ``(BGR uint8 image, (68, 2) pixels)``,
    or skip the calling test when it is missing.  ``name`` as ``"afw/1051618982_1"``."""
    import cv2

    base = shared_dir / "data" / "faces-300w" / name
    if not base.with_suffix(".jpg").is_file():
        pytest.skip(f"{base}.jpg missing")
    return cv2.imread(str(base.with_suffix(".jpg"))), np.loadtxt(base.with_suffix(".pts"))
