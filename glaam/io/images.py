"""Reading images and converting OpenCV's BGR frames to glaam's modes.

Convention: glaam frames are ``uint8``, gray ``(H, W)`` or RGB ``(H, W, 3)``;
OpenCV reads and writes BGR, so every conversion goes through here.
"""

from __future__ import annotations

import os

import cv2
import numpy as np

from glaam.errors import GlaamError
from glaam.io.cvpath import cv_path

MODES = ("gray", "rgb")
#: An image named ``skimage:NAME`` is ``skimage.data.NAME()`` (the demo face is ``skimage:astronaut``).
SKIMAGE_PREFIX = "skimage:"


def check_mode(mode: str) -> str:
    if mode not in MODES:
        raise GlaamError(f"unknown texture mode {mode!r}; choose gray or rgb")
    return mode


def to_mode(image: np.ndarray, mode: str, order: str = "bgr") -> np.ndarray:
    """Convert a gray, BGR(A) or RGB(A) ``uint8`` image to ``mode``.

    ``order`` says how a 3- or 4-channel input is stored ("bgr" from OpenCV,
    "rgb" from scikit-image / matplotlib).
    """
    check_mode(mode)
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise GlaamError(f"expected a uint8 image, got {image.dtype}")
    if image.ndim == 2:
        return image if mode == "gray" else cv2.cvtColor(image, cv2.COLOR_GRAY2RGB)
    if image.ndim != 3 or image.shape[2] not in (3, 4):
        raise GlaamError(f"unsupported image shape {image.shape}")
    if image.shape[2] == 4:
        image = image[..., :3]
    bgr = order == "bgr"
    if mode == "gray":
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY if bgr else cv2.COLOR_RGB2GRAY)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB) if bgr else np.ascontiguousarray(image)


_REDUCED = {
    ("gray", 2): cv2.IMREAD_REDUCED_GRAYSCALE_2, ("gray", 4): cv2.IMREAD_REDUCED_GRAYSCALE_4,
    ("gray", 8): cv2.IMREAD_REDUCED_GRAYSCALE_8, ("rgb", 2): cv2.IMREAD_REDUCED_COLOR_2,
    ("rgb", 4): cv2.IMREAD_REDUCED_COLOR_4, ("rgb", 8): cv2.IMREAD_REDUCED_COLOR_8,
}


def read_image(path: str | os.PathLike, mode: str = "rgb", reduce: int = 1) -> np.ndarray:
    """Read an image file into ``mode``; unreadable files raise :class:`GlaamError`.

    ``reduce`` (1, 2, 4 or 8) decodes at that fraction of the size, which for
    JPEG is several times faster than decoding whole (libjpeg scales in the
    DCT).  Reduced pixel ``x'`` covers original pixels ``[n x', n x' + n)``:
    :func:`glaam.candide.pose.resample_params` with ``factor = 1 / n`` maps
    parameters onto it.
    """
    check_mode(mode)
    if not os.path.isfile(path):
        raise GlaamError(f"image not found: {path}")
    if reduce not in (1, 2, 4, 8):
        raise ValueError(f"reduce must be 1, 2, 4 or 8, got {reduce}")
    flag = cv2.IMREAD_COLOR if reduce == 1 else _REDUCED[(mode, reduce)]
    image = cv2.imread(cv_path(path), flag)
    if image is None:
        raise GlaamError(f"cannot decode image: {path}")
    return to_mode(image, mode)


def load_image(spec: str | os.PathLike) -> np.ndarray:
    """An image file, or ``skimage:NAME`` (``skimage.data.NAME()``), as ``uint8`` BGR ``(H, W, 3)``.

    Raises :class:`GlaamError` for a missing or undecodable file, an unknown
    scikit-image picture, or scikit-image missing.
    """
    s = os.fspath(spec)
    if s.startswith(SKIMAGE_PREFIX):
        name = s[len(SKIMAGE_PREFIX):]
        try:
            import skimage.data  # imported only for the images named skimage:NAME
        except ImportError:
            raise GlaamError(f"{s}: needs scikit-image (pip install scikit-image)") from None
        loader = getattr(skimage.data, name, None) if name.isidentifier() else None
        if not callable(loader):
            raise GlaamError(f"{s}: skimage.data has no image {name!r}")
        img = np.asarray(loader())
        if img.ndim == 2:
            return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        return cv2.cvtColor(np.ascontiguousarray(img[..., :3]), cv2.COLOR_RGB2BGR)
    if not os.path.isfile(s):
        raise GlaamError(f"image not found: {s}")
    img = cv2.imread(cv_path(s), cv2.IMREAD_COLOR)
    if img is None:
        raise GlaamError(f"cannot read image {s} (not an image OpenCV can decode)")
    return img
