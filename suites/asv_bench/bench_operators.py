"""asv speed benchmarks: every viscosity model and the neighbour search.

Layouts are the patch test's padded disordered lattices (Table 3's setting):
40^2 (2.7k particles), 100^2 (11k), 400^2 (168k).  ``setup`` builds the layout
and the neighbour list and calls the timed function once, so numba's JIT (or
loading its on-disk cache) is never timed.
"""
from harness import operators
from harness.cases.patch import PatchCase, _layout
from harness.kernels import support_radius
from harness.neighbours import find_neighbours

SIZES = [40, 100, 400]


def _setup(n, layout="disordered"):
    case = PatchCase(model="VISC-01", n=n, layout=layout)
    _, pos, inside, dx, h = _layout(case)
    return pos, inside, dx, h, (pos**4).sum(1)


class TimeOperators:
    """One Laplacian evaluation, neighbours given (the cost of the pair loop alone)."""

    params = (list(operators.MODELS), SIZES)
    param_names = ["model", "n"]
    timeout = 120

    def setup(self, model, n):
        self.pos, self.inside, self.dx, self.h, self.f = _setup(n)
        self.nb = find_neighbours(self.pos, support_radius("cubic", self.h), self.inside)
        self.time_laplacian(model, n)  # JIT outside the timed region

    def time_laplacian(self, model, n):
        operators.laplacian(model, self.pos, self.f, self.dx**2, self.h,
                            neighbours=self.nb, targets=self.inside)


class TimeNeighbours:
    """Cell-list neighbour search into CSR rows of the measured particles."""

    params = [100, 400]
    param_names = ["n"]
    timeout = 120

    def setup(self, n):
        self.pos, self.inside, self.dx, self.h, _ = _setup(n)
        self.radius = support_radius("cubic", self.h)
        self.time_find_neighbours(n)  # JIT outside the timed region

    def time_find_neighbours(self, n):
        find_neighbours(self.pos, self.radius, self.inside)
