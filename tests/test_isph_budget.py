"""The mode-amplitude budget (harness.isph.budget): every stage of the step is seen,
the viscous share is the model's viscous term on the mode, and observing changes
nothing."""
import dataclasses
import math

import numpy as np
import pytest

from harness.cases.taylor_green import TaylorGreenCase, exact_velocity, viscous_term_error
from harness.isph import Solver
from harness.isph.budget import STAGES, ModeBudget

N = 32
B = -8.0 * math.pi**2 / 100.0       # the exact rate at Re = 100


def _run(steps, observe=True, reorder=None, **fields):
    case = TaylorGreenCase(model="VISC-03", n=N, **fields)
    cfg = case.config()
    if reorder:
        cfg = dataclasses.replace(cfg, reorder_every=reorder)
    solver = Solver(cfg, case.initial_flow(cfg))
    budget = ModeBudget(lambda p: exact_velocity(p, 0.0, case.re), solver.volume)
    if observe:
        solver.observer = budget
    for _ in range(steps):
        solver.step()
    return solver, budget


def _amplitude(solver):
    st = solver.state
    m = exact_velocity(st.pos, 0.0, 100.0)
    return (st.velocity * m).sum() / (m * m).sum()


@pytest.mark.parametrize("fields", [{}, {"shift_carry": 2, "pressure_theta": 0.6}])
def test_every_stage_gets_a_share_and_a_renumbering_none(fields):
    """The shares telescope, so their sum is ln a(t)/a(0) by construction (checked
    against the states themselves, which also checks the first stage seen); what
    this test can catch is a stage that reports nothing (its share stays exactly 0)
    and a change between steps: the renumbering every 4 steps only reorders sums,
    so the ``between`` share must stay at round-off."""
    case_fields = dict(fields, amplitude=0.3)
    solver, budget = _run(12, reorder=4, **case_fields)
    case = TaylorGreenCase(model="VISC-03", n=N, **case_fields)
    a0 = _amplitude(Solver(case.config(), case.initial_flow(case.config())))
    measured = math.log(_amplitude(solver) / a0)
    assert abs(sum(budget.sums.values()) - measured) < 1e-12 * abs(measured)
    assert abs(budget.sums["between"]) < 1e-12 * abs(measured), budget.sums
    assert all(budget.sums[k] != 0.0 for k in ("viscous", "projection", "shifting")), budget.sums


def test_the_viscous_stage_comes_before_the_old_pressures_explicit_part():
    """With pressure_theta < 1 the second step's u* also holds -(1 - theta) dt grad p_n;
    the viscous stage must see u_n + dt nu lap u_n only (computed here apart, with a
    neighbour list of its own: equal to round-off), and the explicit part is far
    above round-off, so seeing it would fail the comparison."""
    from harness import operators
    from harness.kernels import support_radius
    from harness.neighbours import find_neighbours

    case = TaylorGreenCase(model="VISC-03", n=N, pressure_theta=0.6, amplitude=0.3)
    cfg = case.config()
    solver = Solver(cfg, case.initial_flow(cfg))
    solver.step()
    st = solver.state
    nb = find_neighbours(st.pos, support_radius(cfg.kernel, solver.h), period=(1.0, 1.0))
    expected = st.velocity + solver.dt * cfg.nu * operators.laplacian(
        cfg.model, st.pos, st.velocity, solver.volume, solver.h, kernel=cfg.kernel,
        eta=cfg.eta, neighbours=nb)
    seen = {}
    solver.observer = lambda stage, pos, vel, fluid: seen.setdefault(stage, vel.copy())
    explicit = solver.dt * (1 - cfg.pressure_theta) * np.abs(st.grad_p).max()
    solver.step()
    assert np.abs(seen["viscous"] - expected).max() < 1e-12
    assert explicit > 1e-6, explicit


def test_the_first_steps_viscous_share_is_the_models_lattice_error_on_the_mode():
    """On the lattice at t = 0 the velocity is the exact mode, so the prediction's
    amplitude ratio is 1 + dt nu <L m, m>/<m, m> = 1 + dt b (1 + e), e the model's
    error on the mode (viscous_term_error, computed apart from the solver)."""
    solver, budget = _run(1)
    e = viscous_term_error("VISC-03", _lattice(), solver.volume, solver.h)
    dt = solver.dt
    expected = math.log(1.0 + dt * B * (1.0 + e)) / (B * dt) - 1.0
    share = budget.shares(B, dt)["viscous"]
    assert abs(share - expected) < 1e-9, (share, expected)
    # the lattice error is not zero at 32^2 (second order in h: -1.04 %), so the
    # comparison can fail
    assert e < -1e-3, e


def _lattice():
    from harness import particles
    return particles.lattice(N, 2, pad=0)[0]


def test_without_shifting_its_share_is_zero_and_observing_changes_nothing():
    solver, budget = _run(6, shift_a=0.0)
    assert budget.sums["shifting"] == 0.0
    plain, _ = _run(6, observe=False, shift_a=0.0)
    assert np.array_equal(plain.state.velocity, solver.state.velocity)
    assert np.array_equal(plain.state.pos, solver.state.pos)


def test_the_observer_sees_the_stages_in_order():
    seen = []
    case = TaylorGreenCase(model="VISC-03", n=N)
    cfg = case.config()
    solver = Solver(cfg, case.initial_flow(cfg), observer=lambda s, *a: seen.append(s))
    solver.step()
    solver.step()
    assert seen == list(STAGES) * 2


def test_the_budget_command_prints_rows_and_refuses_bad_fields_in_one_line(capsys):
    from harness import cli

    assert cli.main(["budget", "model=VISC-03", "n=16", "t_end=0.06", "--every", "0.02"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    rows = [line.split() for line in out[2:]]
    assert len(rows) == 3 and abs(float(rows[-1][0]) - 0.06) < 0.01, out
    # the sum column is the three shares' sum (to the printed digits)
    for r in rows:
        assert abs(sum(float(v) for v in r[1:4]) - float(r[4])) < 2e-3, r
    # the last column: the projection's time error in closed form, at each row's step
    from harness.cases.taylor_green import projection_time_share
    dt = TaylorGreenCase(model="VISC-03", n=16).config().time_step()
    for r in rows:
        steps = round(float(r[0]) / dt)
        assert float(r[5]) == pytest.approx(100 * projection_time_share(dt, 100.0, steps),
                                            abs=1e-3), r
        assert float(r[5]) > 1.0, r     # about 25 % at 16^2's step (dt = 0.02)
    # at theta < 1 the column follows the weights 1, 2 theta - 1, ... (0.2 at 0.6);
    # a field after --every is a field as well
    assert cli.main(["budget", "model=VISC-03", "n=16", "t_end=0.06", "--every", "0.06",
                     "pressure_theta=0.6"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1].split()
    steps = round(float(last[0]) / dt)
    assert float(last[5]) == pytest.approx(
        100 * projection_time_share(dt, 100.0, steps, 0.6), abs=1e-3), last
    assert float(last[5]) < 0.75 * float(rows[-1][5]), (last, rows[-1])
    for argv, what in ((["model=VISC-9", "n=16"], "unknown model"),
                       (["model=VISC-03", "n=16", "bogus=1"], "bogus: unknown parameter"),
                       (["model=VISC-03"], "missing required parameter 'n'"),
                       (["model=VISC-03", "n"], "FIELD=VALUE"),
                       (["model=VISC-03", "n=abc"], "n = 'abc': expected int"),
                       (["model=VISC-03", "n=16.5"], "expected int"),
                       (["model=VISC-03", "n=16", "t_end=inf"], "finite"),
                       (["model=VISC-03", "n=16", "n=20"], "n given twice"),
                       (["model=VISC-03", "n=16", "t_end=0.001"], "less than half a step"),
                       (["model=VISC-03", "n=16", "--every", "inf"], "--every inf")):
        assert cli.main(["budget", *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and what in err[0], err
