"""asv benchmarks (see asv.conf.json).  Speed: time_*; accuracy: track_*."""
