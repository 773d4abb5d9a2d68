"""asv accuracy benchmarks: the patch test's errors and convergence orders, and the
quick cavity's u_min error against Ghia.

``track_*`` values are deterministic (seeded layouts), so any change between
commits is a change of the numerics, not noise; ``asv compare`` / ``asv
continuous`` flag it like a slowdown (a larger error is "worse").
"""
from harness import operators
from harness.analysis import fit_order
from harness.cases.patch import PatchCase

LAYOUTS = ["uniform", "disordered"]
ORDER_SIZES = (20, 40, 80)


def _err(model, n, layout):
    return PatchCase(model=model, n=n, layout=layout, repeats=1).run()["err_eq21"]


class TrackPatchError:
    """Eq. 21 error of each model at 40^2 (Tables 1 and 2 of the paper)."""

    params = (list(operators.MODELS), LAYOUTS)
    param_names = ["model", "layout"]
    unit = "Eq. 21 mean |num-exact|/|num|"
    timeout = 120

    def track_err_eq21(self, model, layout):
        return _err(model, 40, layout)


class TrackConvergenceOrder:
    """k in N (error ~ N^-k) fitted over 20^2, 40^2, 80^2 (Figures 3 and 5).

    Larger is better; asv's regression direction is "larger is worse" for
    every benchmark, so an *improvement* of the order shows as a regression
    and a loss of order as an improvement: read the sign, not the colour.
    """

    params = (list(operators.MODELS), LAYOUTS)
    param_names = ["model", "layout"]
    unit = "k in N (error ~ N^-k)"
    timeout = 300

    def track_order_k(self, model, layout):
        errs = [_err(model, n, layout) for n in ORDER_SIZES]
        return fit_order([n * n for n in ORDER_SIZES], errs)


class TrackCavityError:
    """|u_min - u_min,Ghia| of the quick cavity (Re = 100, dx = 0.05, t = 10):
    the solver's accuracy in a real viscous flow, tracked across commits.

    Deterministic (lattice start, fixed step count), so a change is a change of
    the numerics; dx = 0.025, where cavity_quick's gates sit, takes about 30 s
    per model, this about 10 s.
    """

    params = (["VISC-01", "VISC-03", "VISC-04"],)
    param_names = ["model"]
    unit = "|u_min - u_min,Ghia|, Re = 100"
    timeout = 300

    def setup(self, model):
        from pathlib import Path

        from harness import reference

        # asv's own environments install a wheel, which lacks the repository's
        # reference/ (Ghia's tables): read them from the checkout beside this file
        if not reference.REFERENCE_DIR.exists():
            reference.REFERENCE_DIR = Path(__file__).resolve().parents[2] / "reference"

    def track_err_u_min(self, model):
        from harness.cases.cavity import CavityCase

        return CavityCase(model=model, n=20, re=100.0, t_end=10.0,
                          checkpoint_every=0).run()["err_u_min"]
