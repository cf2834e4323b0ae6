"""MPEG-4 Face Animation: FAP files from tracked action units, and their replay."""
