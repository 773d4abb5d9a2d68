"""asv benchmarks (see asv.conf.json and the README).

Speed: ``time_*`` in :mod:`.bench_operators` (numba's JIT runs in ``setup``,
never in the timed region).  Accuracy: ``track_*`` in :mod:`.bench_accuracy`,
so an accuracy regression shows in ``asv compare`` exactly like a slowdown.
"""
