"""Tracking: the tracker, its search, per-frame results and the frame loop over a video."""
