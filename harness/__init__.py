"""Verification and benchmark harness for SPH viscosity-term formulations.

Reproduces and extends Zheng, Ma & Shao (2018), *Study on SPH viscosity term
formulations*, Appl. Sci. 8:249.  See README.md.
"""
__version__ = "0.1.0"
