"""The file suffixes glaam takes for images (an image folder is a video of them); no imports, so
that a process that only lists inputs (``glaam batch``'s own) need not load OpenCV."""

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")
