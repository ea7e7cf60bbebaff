"""Data layer: sequences (frames + labels), MOT text files, point labels, synthetic data."""
