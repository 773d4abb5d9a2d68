"""The wall particles' velocity in the PPE's div u* (SolverConfig.wall_prediction).

Adami's wall pressure (Adami, Hu & Adams 2012, Eq. 27) is the pressure that holds
a wall particle against g - a_w.  In the projection that pressure's gradient takes
the wall from u_w + dt g to u_w, as grad P takes the fluid from u* to u_(n+1).  So
the consistent div u* sees the walls at u_w + dt g ("body_force").  With the walls
at u_w ("fixed"), a fluid at rest next to a wall has u* = dt g against a wall at 0:
a divergence of order dt g / h that the PPE answers with a pressure that is not
hydrostatic, and the tank at rest starts to move, in proportion to dt.
"""
import numpy as np
import pytest

from harness.cases.base import CaseError
from harness.cases.hydrostatic import HydrostaticCase, hydrostatic_pressure, tank_layout
from harness.cases.isph_common import initial_state
from harness.isph import Solver, SolverConfig


def tank_at_rest(n, prediction, model="VISC-03"):
    """The hydrostatic suite's tank (g = 1, 4 wall layers) at rest with p = rho g depth."""
    pos, wall = tank_layout(n)
    cfg = SolverConfig(model=model, dx=1 / n, nu=0.01, gravity=(0.0, -1.0),
                       wall_prediction=prediction)
    state = initial_state(pos, np.zeros_like(pos), wall)
    state.pressure[:] = hydrostatic_pressure(pos)
    return Solver(cfg, state, domain=(np.zeros(2), np.ones(2)))


def max_speed(solver):
    return float(np.linalg.norm(solver.state.velocity[solver.fluid], axis=1).max())


def test_the_predicted_walls_keep_the_tank_at_rest_through_one_step():
    """One step from the exact hydrostatic state at the CFL step (n = 20, dt = 0.01625).

    Measured: max |u| = 0.108 dt g with the walls at u_w (the second fluid row,
    over the bottom wall) and 2.3e-3 dt g with the walls predicted (the same for
    every model: the viscous term of a fluid at rest is zero).  What the predicted
    walls leave is not theirs: the fluid moves down dt^2 g = 0.5 % of dx against
    the fixed wall lattice, so Eq. 14's Laplacian is no longer exact for the linear
    pressure across the wall (1.5e-3 dt g with alpha = 0 and no shifting, and the
    same with the PPE solved to 1e-12).  Bounds: 0.05 dt g, half the measured value,
    from below for the walls at u_w; 0.01 dt g, four times the measured value, from
    above for the predicted walls."""
    moved = {}
    for prediction in ("fixed", "body_force"):
        s = tank_at_rest(20, prediction)
        s.step()
        moved[prediction] = max_speed(s) / s.dt  # in units of dt g (g = 1)
    assert moved["fixed"] > 0.05
    assert moved["body_force"] < 0.01


def test_the_predicted_walls_meet_the_spurious_velocity_gate_at_the_cfl_step():
    """The hydrostatic suite's failing gate, in small: n = 20 at the CFL step to t = 1.

    The ISPH issue's limit is 1e-3 sqrt(g H).  Measured: 1.1e-2 with the walls at
    u_w (the start-up transient), 1.2e-4 with the walls predicted."""
    fixed = HydrostaticCase(model="VISC-03", n=20, wall_prediction="fixed").run()
    predicted = HydrostaticCase(model="VISC-03", n=20).run()
    assert fixed["spurious_velocity"] > 1e-3
    assert predicted["spurious_velocity"] < 1e-3
    assert predicted["pressure_error_max"] < 1e-3  # measured 5e-5 (0.6 % with "fixed")


def test_without_a_body_force_the_two_predictions_are_the_same_scheme():
    """The field is id-neutral because, with g = 0, both put the walls at u_w:
    the same step, bit for bit (a lid-driven box, the cavity's kind of walls)."""
    n = 12
    pos, wall = tank_layout(n)
    vel = np.zeros_like(pos)
    vel[wall & (pos[:, 1] > 1), 0] = 1.0
    out = []
    for prediction in ("fixed", "body_force"):
        cfg = SolverConfig(model="VISC-04", dx=1 / n, nu=0.01, wall_prediction=prediction)
        s = Solver(cfg, initial_state(pos, vel.copy(), wall),
                   domain=(np.zeros(2), np.ones(2)))
        for _ in range(3):
            s.step()
        out.append((s.state.pos.copy(), s.state.velocity.copy(), s.state.pressure.copy()))
    for a, b in zip(*out):
        assert np.array_equal(a, b)


def test_bad_wall_prediction_is_a_clear_error():
    with pytest.raises(ValueError, match="wall_prediction must be one of body_force, fixed"):
        SolverConfig(model="VISC-01", dx=0.1, nu=0.01, wall_prediction="moving")
    with pytest.raises(CaseError, match="wall_prediction = 'moving'"):
        HydrostaticCase(model="VISC-01", n=20, wall_prediction="moving")
    from harness.cases.taylor_green import TaylorGreenCase

    with pytest.raises(CaseError, match="wall_prediction.*no walls"):
        TaylorGreenCase(model="VISC-01", n=20, wall_prediction="fixed")


@pytest.mark.parametrize("kind,stale", [("hydrostatic", True), ("couette", False)])
def test_records_from_before_the_field_are_stale_only_where_a_body_force_acts(
        tmp_path, capsys, kind, stale):
    """A record written before ``wall_prediction`` existed lacks the field and has the
    default's id.  Where a body force acts (hydrostatic, Poiseuille) it ran the walls
    at u_w, not the default, so the runner reruns it and the reports do not read it;
    elsewhere (Couette: no force) it is the default's scheme and is kept."""
    from harness.runner import Store, run_suite, suite_records
    from harness.suite import load_suite

    suite_file = tmp_path / "s.toml"
    extra = "t_end = 1.0\n" if kind == "couette" else "t_end = 0.05\n"
    suite_file.write_text(f'name = "s"\nkind = "{kind}"\n[defaults]\nmodel = "VISC-03"\n'
                          f'n = 8\n{extra}[[cases]]\nshift_a = 0.0\n')
    suite = load_suite(suite_file)
    store = Store(tmp_path / "store")
    assert run_suite(suite, store, progress=False).ok == 1
    (record,) = store.records("s")
    assert record["wall_prediction"] == "body_force"  # new records carry it
    old = {k: v for k, v in record.items() if k != "wall_prediction"}
    old["from_before"] = True
    store.write(old)

    from harness import cli

    assert cli.main(["list", str(suite_file), "--store", str(tmp_path / "store")]) == 0
    listed = capsys.readouterr().out.split()[0]
    assert listed == ("stale" if stale else "ok")

    summary = run_suite(suite, store, progress=False)
    assert (summary.ok, summary.skipped) == ((1, 0) if stale else (0, 1))
    (read,) = suite_records(suite, store)
    assert ("from_before" in read) is not stale
    assert read["wall_prediction"] == "body_force"
