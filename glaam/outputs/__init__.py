"""What ``glaam track`` writes: the per-frame CSVs, the FAP file, the overlay video, the timings."""
