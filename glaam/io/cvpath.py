"""File names for OpenCV, as the OS gives them."""

from __future__ import annotations

import os


def cv_path(path: str | os.PathLike) -> bytes:
    """``path`` as the bytes the OS names the file with, for OpenCV's ``imread``,
    ``imwrite``, ``VideoCapture`` and ``VideoWriter``.

    OpenCV's Python binding converts a ``str`` to UTF-8 and crashes the
    process (a segmentation fault) on a name that is not valid UTF-8, which
    Python holds as surrogate escapes; it takes bytes as they are.
    """
    return os.fsencode(path)
