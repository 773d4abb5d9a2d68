"""One neighbour search per step: the list built at the predicted positions r* also
serves r_{n+1} and the next step while the particles stay within half the skin of
where it was built (Solver._r_star_list_holds)."""
import numpy as np
import pytest

from harness.cases.taylor_green import TaylorGreenCase
from harness.isph import FlowState, Solver
from harness.neighbours import MIN_PERIOD_RADII, brute_force_pairs, find_neighbours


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
    solver._r_star_list_holds = lambda *args: answers.append(check(*args)) or answers[-1]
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
            solver._r_star_list_holds = lambda *args: False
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


def test_the_next_search_takes_the_skin_the_last_move_needs():
    """The next search's skin leaves SKIN_MARGIN times the last r_{n+1} - r* as room
    beside the shift's clip: 2 (1.5 m + clip), from ``skin`` dx (a tiny move, the
    lattice start) up to twice that."""
    solver = _solver()
    cfg, dx = solver.cfg, solver.cfg.dx
    clip = cfg.shift_clip()
    assert solver._next_skin(1e-6 * dx) == cfg.skin * dx
    assert solver._next_skin(0.02 * dx) == pytest.approx(2 * (1.5 * 0.02 * dx + clip))
    assert solver._next_skin(1.0 * dx) == pytest.approx(2 * cfg.skin * dx)
    plain = _solver(shift_a=0.0)
    assert plain._next_skin(0.1 * dx) == pytest.approx(0.3 * dx)
    # the check sizes the next skin, and a list of the larger skin has more room
    r_star = solver.state.pos.copy()
    r_new = r_star.copy()
    r_new[5, 0] += 0.02 * dx                   # twice the default room of 0.01 dx
    assert not solver._r_star_list_holds(r_star, r_new)
    assert solver.skin == pytest.approx(2 * (1.5 * 0.02 * dx + clip))
    wide = find_neighbours(r_star, solver.support + solver.skin, period=solver.per)
    assert solver._r_star_list_holds(r_star, r_new, wide)


def test_the_skin_stays_within_the_periodic_box_limit():
    """A periodic box must hold MIN_PERIOD_RADII search radii: the cap is the smaller
    of twice ``skin`` dx and what the box leaves, and never below ``skin`` dx."""
    solver = _solver()
    assert solver._skin_cap() == pytest.approx(2 * solver.cfg.skin * solver.cfg.dx)
    coarse = _solver(n=8)          # 1 / 2.5 - 2.6 / 8 = 0.075: 0.6 dx, above the cap
    assert coarse._skin_cap() == pytest.approx(2 * coarse.cfg.skin * coarse.cfg.dx)
    coarse.per[:] = 0.9            # 0.36 - 0.325 = 0.035: 0.28 dx
    assert coarse._skin_cap() == pytest.approx(0.9 / MIN_PERIOD_RADII - coarse.support,
                                               abs=1e-9)
    find_neighbours(coarse.state.pos % 0.9, coarse.support + coarse._skin_cap(),
                    period=coarse.per)     # accepted by the search
    coarse.per[:] = 0.85           # the box leaves less than the skin: stays at skin dx
    assert coarse._skin_cap() == coarse.cfg.skin * coarse.cfg.dx


def test_a_developed_cavity_searches_once_per_step_where_a_fixed_skin_searched_twice():
    """The n = 100 cylinder cavity at Re = 1000 (the campaign's configuration, 10k
    particles): from about step 40 its r_{n+1} - r* outgrows the room that the default
    skin leaves beside the clip (0.01 dx), and with a fixed skin every such step
    searched again at r_{n+1} (2.1 searches per step measured over steps 60-120).  The
    sized skin keeps the r* list serving, and the list the run ends with still holds
    every pair within the support (scipy's k-d tree as the reference)."""
    from scipy.spatial import cKDTree

    from harness.cases.cavity import CavityCase, cavity_layout, reflect_into, wall_geometry
    from harness.cases.isph_common import config_for, initial_state

    case = CavityCase(model="VISC-04", n=100, re=1000.0, cylinder=True)
    cfg = config_for(case, nu=1.0 / case.re, u_ref=1.0)
    pos, vel, wall = cavity_layout(case.n, cylinder=True)
    solver = Solver(cfg, initial_state(pos, vel, wall), constraint=reflect_into(True),
                    wall_geometry=wall_geometry(True))
    default_room = 0.5 * cfg.skin * cfg.dx - cfg.shift_clip()
    searches, beyond = [0], []
    search, check = solver._neighbours, solver._r_star_list_holds

    def counted(*args, **kw):
        searches[0] += 1
        return search(*args, **kw)

    def watched(r_star, r_new, nb=None):
        beyond.append(solver._largest_move(r_star, r_new) > default_room)
        return check(r_star, r_new, nb)

    solver._neighbours, solver._r_star_list_holds = counted, watched
    for _ in range(60):
        solver.step()
    searches[0], beyond[:] = 0, []
    for _ in range(60):
        solver.step()
    assert np.mean(beyond) > 0.5            # a fixed skin would search twice here
    assert searches[0] / 60 < 1.25          # reflections add a few searches
    assert solver.skin > cfg.skin * cfg.dx
    tree = cKDTree(solver.state.pos)
    pairs = tree.query_pairs(solver.support * (1 - 1e-12), output_type="ndarray")
    listed = _listed(solver._nb)
    needed = set(map(tuple, pairs.tolist())) | set(map(tuple, pairs[:, ::-1].tolist()))
    assert needed <= listed


def test_the_end_of_step_check_measures_the_room_of_the_list_carried_not_the_next_skin():
    """The next search's skin may be wider than that of the list a step carries; the
    end-of-step check must measure moves against the carried list's half skin.  No
    shifting (the room is the whole half skin), two steps with the 0.2 dx skin, then
    the next skin forced to 0.4 dx and a particle kicked by 0.15 dx after the step:
    beyond the carried r* list's room (0.1 dx), within the next skin's (0.2 dx).  The
    step searches again, with the wider skin, and every pair within the support is
    listed."""
    solver = _solver(shift_a=0.0)
    dx = solver.cfg.dx
    solver.step()
    solver.step()
    assert solver.skin == pytest.approx(solver.cfg.skin * dx)
    solver._next_skin = lambda move: 0.4 * dx

    def constraint(pos, vel, fluid):
        pos[3, 0] += 0.15 * dx
        return 1

    searched = []
    search = solver._neighbours
    solver._neighbours = lambda pos, timed=True: searched.append(pos.copy()) or search(pos)
    solver.constraint = constraint
    solver.step()
    assert len(searched) == 2           # at r*, and again at the end after the kick
    assert solver._nb.radius == pytest.approx(solver.support + 0.4 * dx)
    needed = brute_force_pairs(solver.state.pos, solver.support, period=solver.per)
    assert needed <= _listed(solver._nb)


def test_a_skin_taken_over_from_another_configuration_is_held_within_this_ones_bounds():
    """A state whose skin another configuration sized (wider than this one's cap, or
    below its least skin) is searched with this configuration's bounds."""
    solver = _solver()
    least = solver.cfg.skin * solver.cfg.dx
    solver.state.skin = 5.0 * least
    assert solver.skin == pytest.approx(solver._skin_cap())
    solver.state.skin = 0.1 * least
    assert solver.skin == least
    solver.state.skin = None
    assert solver.skin == least


def test_a_checkpoint_carries_the_next_searchs_skin(tmp_path):
    """FlowState.save / load keep the sized skin (and None where none was sized)."""
    solver = _solver()
    solver.state.skin = 0.0123
    solver.state.save(tmp_path / "a.npz")
    assert FlowState.load(tmp_path / "a.npz").skin == 0.0123
    solver.state.skin = None
    solver.state.save(tmp_path / "b.npz")
    assert FlowState.load(tmp_path / "b.npz").skin is None
