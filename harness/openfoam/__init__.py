"""OpenFOAM (icoFoam) references by subprocess: templates, case writing, runs, sampling, store.

* :mod:`.env`: finding OpenFOAM (``/usr/share/openfoam``, Debian's v1912) and
  its environment; :class:`~.env.OpenFOAMMissing` says how to install it.
* :mod:`.spec`: what a case is (cavity / cavity with cylinder, Re, mesh) and
  its time schedule (Courant-based dt, steady-state criterion).
* :mod:`.case`: a case directory from ``templates/`` via foamlib.
* :mod:`.run`: blockMesh, checkMesh, icoFoam (serial or mpirun), logs,
  failure and divergence detection, the segmented run to steady state.
* :mod:`.sample`: centre lines and the |U| grid.
* :mod:`.metrics`: u_min and its location, deviation from Ghia et al.
* :mod:`.store`: ``reference/openfoam/<case-id>/`` -- build, load, list, compare.
* :mod:`.cli`: ``harness reference build | check | list``.

Importing this package imports nothing heavy; foamlib is imported only when a
case is written or a field read.
"""
