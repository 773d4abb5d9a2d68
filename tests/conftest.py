import numpy as np
import pytest

from harness import particles
from harness.kernels import support_radius


def last_ppe_system(solver, steps):
    """Run ``steps`` solver steps and return the arguments of the last PPE solve:
    a dict with a, rhs, x0 (copies) and the keyword options (singular, absorb, ...)."""
    captured = {}
    solve = solver.pressure_solver.solve

    def capture(a, rhs, x0, step, **options):
        captured.update(a=a, rhs=np.array(rhs), x0=np.array(x0), **options)
        return solve(a, rhs, x0, step, **options)

    solver.pressure_solver.solve = capture
    for _ in range(steps):
        solver.step()
    solver.pressure_solver.solve = solve
    return captured


class Killed(Exception):
    """Raised by :func:`kill_case_after` where a killed process would have stopped."""


def kill_case_after(monkeypatch, case, steps):
    """Run ``case.run()`` as a process killed after ``steps`` solver steps: its
    checkpoints up to then stay in HARNESS_CHECKPOINT_DIR, nothing is recorded."""
    from harness.isph import Solver

    real_run = Solver.run

    def killed(self, t_end, *, callback=None):
        real_run(self, steps * self.dt, callback=callback)
        raise Killed

    with monkeypatch.context() as m:
        m.setattr(Solver, "run", killed)
        with pytest.raises(Killed):
            case.run()


def make_lattice(n, dim=2, c=1.3, kernel="cubic", amplitude=0.0, seed=7):
    """Padded lattice on the unit box: (pos, inside, dx, h)."""
    dx = 1.0 / n
    h = c * dx
    pad = int(np.ceil(support_radius(kernel, h) / dx + 0.5 * amplitude)) + 1
    pos, inside = particles.lattice(n, dim, pad)
    pos = particles.perturb(pos, dx, amplitude, seed)
    return pos, inside, dx, h


#: the cases of the tiny patch suite several test files run (8 cases, ~1 s)
TINY_CASES = """
kind = "patch"
[defaults]
repeats = 1
[[cases]]
model = ["VISC-01", "VISC-03"]
n = [10, 20]
layout = ["uniform", "disordered"]
"""

TINY_GATE = """
[[gates]]
name = "VISC-03 below VISC-01, disordered"
type = "less_than"
why = "test"
metric = "err_eq21"
where = { layout = "disordered" }
a = { model = "VISC-03" }
b = { model = "VISC-01" }
"""


def tiny_suite(name="tiny", description="", gate=True):
    """TOML text of the tiny patch suite (with its one gate unless gate=False)."""
    head = f'name = "{name}"\n' + (f'description = "{description}"\n' if description else "")
    return head + TINY_CASES + (TINY_GATE if gate else "")


@pytest.fixture
def lattice():
    return make_lattice


@pytest.fixture
def ppe_solves(monkeypatch):
    """The CG iterations of every PPE solve from here on, in order (a list the test
    reads; PressureSolver.solve is wrapped for the test's duration)."""
    from harness.isph import ppe

    solves = []
    real_solve = ppe.PressureSolver.solve

    def counted(self, *args, **kw):
        out = real_solve(self, *args, **kw)
        solves.append(self.last_iterations)
        return out
    monkeypatch.setattr(ppe.PressureSolver, "solve", counted)
    return solves
