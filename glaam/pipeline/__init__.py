"""Whole workflows over the library: tracking a video into files, the end-to-end demo."""
