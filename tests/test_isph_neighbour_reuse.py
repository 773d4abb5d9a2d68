"""One neighbour search per step: the list built at the predicted positions r* also
serves r_{n+1} and the next step while the particles stay within half the skin of
where it was built (Solver._r_star_list_holds)."""
import numpy as np

from harness.cases.taylor_green import TaylorGreenCase
from harness.isph import Solver
from harness.neighbours import brute_force_pairs


def _solver(n=40, **fields):
    # 40^2 from 0.5 dx of disorder: r_{n+1} - r* stays below the room (0.0063 dx at
    # most in the first ten steps, the room 0.01 dx), so the list is reused
    case = TaylorGreenCase(model="VISC-03", n=n, amplitude=0.5, **fields)
    cfg = case.config()
    return Solver(cfg, case.initial_flow(cfg))


def _listed(nb):
    rows = np.repeat(np.arange(nb.indptr.size - 1), np.diff(nb.indptr))
    return set(zip(rows.tolist(), nb.indices.tolist()))


def test_the_carried_list_holds_every_pair_within_the_support_after_the_shift():
    """After each step the list the next step will use (built at r* of this one)
    holds every pair closer than the kernel support at the shifted positions: the
    invariant the reuse must keep (brute force, periodic minimum image)."""
    solver = _solver()
    check, answers = solver._r_star_list_holds, []
    solver._r_star_list_holds = lambda r_star, r_new: answers.append(check(r_star, r_new)) \
        or answers[-1]
    for _ in range(8):
        solver.step()
        needed = brute_force_pairs(solver.state.pos, solver.support, period=solver.per)
        assert needed <= _listed(solver._nb)
    # the step must actually take the shortcut, else this test checks nothing new
    assert answers == [True] * 8


def test_reusing_the_list_changes_the_results_only_by_the_order_of_sums():
    """Ten steps with the r* list reused against ten with a fresh search at r_{n+1}:
    the same pairs within the support, summed in another order."""
    runs = []
    for reuse in (True, False):
        solver = _solver()
        if not reuse:
            solver._r_star_list_holds = lambda r_star, r_new: False
        for _ in range(10):
            solver.step()
        runs.append(solver.state)
    assert np.allclose(runs[0].pos, runs[1].pos, rtol=0, atol=1e-12)
    assert np.allclose(runs[0].velocity, runs[1].velocity, rtol=0, atol=1e-10)


def test_a_move_beyond_the_room_left_by_the_shift_searches_anew():
    """The room is half the skin minus the shift's clip (0.1 - 0.09 dx with the
    defaults), measured across a periodic wrap by the minimum image."""
    solver = _solver()
    cfg = solver.cfg
    room = 0.5 * cfg.skin * cfg.dx - cfg.shift_clip()
    r_star = solver.state.pos.copy()
    for step, holds in ((0.99 * room, True), (1.01 * room, False)):
        r_new = r_star.copy()
        r_new[5, 0] += step
        assert solver._r_star_list_holds(r_star, r_new) is holds
    wrapped = r_star.copy()
    wrapped[5, 0] = (r_star[5, 0] - 0.5 * room) % solver.per[0]
    wrapped[7, 1] = r_star[7, 1] + solver.per[1] - 0.5 * room   # one box length away
    assert solver._r_star_list_holds(r_star, wrapped)
    # without shifting the whole half skin is room
    plain = _solver(shift_a=0.0)
    r_new = r_star.copy()
    r_new[5, 0] += 0.9 * 0.5 * cfg.skin * cfg.dx
    assert plain._r_star_list_holds(r_star, r_new)


def test_a_step_searches_anew_where_the_carried_list_no_longer_holds():
    """A constraint that moves a particle by 0.6 of the skin after the shift: the
    list built at r* can miss that particle's pairs, so the step searches again at
    its end, before its record and the next step use the list, and every pair
    within the support is listed again."""
    solver = _solver()
    kick = 0.6 * solver.cfg.skin * solver.cfg.dx

    def constraint(pos, vel, fluid):
        pos[3, 0] += kick
        return 1

    searched = []
    search = solver._neighbours
    solver._neighbours = lambda pos, timed=True: searched.append(pos.copy()) or search(pos)
    solver.step()                 # the first step searches at r_n and at r*
    first = len(searched)
    solver.step()                 # reused: one search, at r*
    assert len(searched) == first + 1
    solver.constraint = constraint
    solver.step()                 # at r*, and again at the end after the kick
    assert len(searched) == first + 3
    assert np.array_equal(searched[-1], solver.state.pos)
    needed = brute_force_pairs(solver.state.pos, solver.support, period=solver.per)
    assert needed <= _listed(solver._nb)
