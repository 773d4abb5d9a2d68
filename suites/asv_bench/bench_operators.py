"""asv benchmarks of the operator registry and the patch-test accuracy."""
from harness import operators
from harness.cases.patch import PatchCase, _layout
from harness.kernels import support_radius
from harness.neighbours import find_neighbours


def _setup(n, layout="disordered"):
    case = PatchCase(model="VISC-01", n=n, layout=layout)
    _, pos, inside, dx, h = _layout(case)
    return pos, inside, dx, h, (pos**4).sum(1)


class TimeOperators:
    params = (list(operators.MODELS), [100, 400])
    param_names = ["model", "n"]

    def setup(self, model, n):
        self.pos, self.inside, self.dx, self.h, self.f = _setup(n)
        self.nb = find_neighbours(self.pos, support_radius("cubic", self.h), self.inside)
        self.time_laplacian(model, n)  # JIT outside the timed region

    def time_laplacian(self, model, n):
        operators.laplacian(model, self.pos, self.f, self.dx**2, self.h,
                            neighbours=self.nb, targets=self.inside)


class TimeNeighbours:
    params = [100, 400]
    param_names = ["n"]

    def setup(self, n):
        self.pos, self.inside, self.dx, self.h, _ = _setup(n)
        self.time_find_neighbours(n)

    def time_find_neighbours(self, n):
        find_neighbours(self.pos, support_radius("cubic", self.h), self.inside)


class TrackPatchError:
    """Eq. 21 error of each model at 40^2, so an accuracy regression shows in asv."""

    params = (list(operators.MODELS), ["uniform", "disordered"])
    param_names = ["model", "layout"]
    unit = "Eq. 21 mean relative error"

    def track_err_eq21(self, model, layout):
        return PatchCase(model=model, n=40, layout=layout, repeats=1).run()["err_eq21"]
