"""Formula audit: every printed equation implemented, its verdict and its test.

Notation as in :mod:`harness.operators`.  "Consistent as printed" means a
Taylor expansion of the printed form tends to the intended derivative; the
named test checks that claim numerically.  The report renders this table.
"""

FORMULA_AUDIT = [
    {"equation": "Eq. 1", "printed": "f_i = sum_j V_j f_j W_ij",
     "verdict": "consistent as printed (self term j = i included)",
     "implemented": "operators.interpolate; in the solver's step the PPE assembly's source sum (isph.ppe.assemble with a velocity: f = 1, the same pair term, _kernel_weight)",
     "test": "tests/test_operators.py::test_divergence_eq4_and_interpolation_eq1"},
    {"equation": "Eq. 2", "printed": "grad f_i = sum_j V_j f_j grad_i W_ij",
     "verdict": "consistent as printed (zeroth-order consistent only where sum_j V_j grad W = 0)",
     "implemented": "operators.gradient(corrected=False); in the shifting operators.gradient_and_concentration_gradient (f = 1, the same pair factor pair_f)",
     "test": "tests/test_operators.py::test_plain_gradient_eq2_and_pressure_gradient_eq3_on_lattice"},
    {"equation": "Eq. 3", "printed": "grad P_i = rho_i sum_j m_j (P_j/rho_j^2 + P_i/rho_i^2) grad_i W_ij",
     "verdict": "consistent as printed",
     "implemented": "operators.pressure_gradient (constant density)",
     "test": "tests/test_operators.py::test_plain_gradient_eq2_and_pressure_gradient_eq3_on_lattice"},
    {"equation": "Eq. 4", "printed": "div u_i = -(1/rho_i) sum_{i=1}^N m_j u_ij . grad_i W_ij",
     "verdict": "consistent; the summation index is misprinted (i for j)",
     "implemented": "operators.divergence (sum over j); in the solver's step the PPE assembly's source sum (isph.ppe.assemble with a velocity: the same pair term, operators.divergence_pair)",
     "test": "tests/test_operators.py::test_divergence_eq4_and_interpolation_eq1"},
    {"equation": "Eq. 14", "printed": "sum_j m_j 8/(rho_i+rho_j)^2 P_ij r_ij . grad_i W /(r_ij^2+eta^2)",
     "verdict": "consistent as printed; for constant density it is (1/rho) times the VISC-01 form, "
                "so the PPE will call the VISC-01 operator (ISPH issue)",
     "implemented": "operators.laplacian('VISC-01', ...)",
     "test": "tests/test_operators.py::test_visc01_on_lattice_is_the_lattice_moment_times_lap"},
    {"equation": "Eq. 15", "printed": "2 sum_j V_j u_ij r_ij . grad_i W /(r_ij^2+eta^2)",
     "verdict": "consistent as printed (u_ij = u_i - u_j); on a lattice it equals -tr(M)/d lap u, "
                "so its error is the lattice-sum error of the kernel moment (1e-2 at h = 1.3 dx)",
     "implemented": "VISC-01",
     "test": "tests/test_operators.py::test_visc01_on_lattice_is_the_lattice_moment_times_lap"},
    {"equation": "Eq. 16", "printed": "sum_j V_j u_ij (d2W/dr2 - (1/r) dW/dr)",
     "verdict": "misprint: tends to -2 lap u in 2D (-5/2 in 3D). Consistent form (Gotoh et al. 2014, "
                "the Laplacian of the kernel): sum_j V_j (u_j - u_i)(W'' + (d-1) W'/r)",
     "implemented": "VISC-02 (consistent form); VISC-02-printed kept for the test only",
     "test": "tests/test_operators.py::test_printed_eq16_does_not_converge_to_the_laplacian"},
    {"equation": "Eq. 17", "printed": "(H_bb^{-1}/kappa) {2 sum V_j u_ij r_ij.grad W/(r^2+eta^2) - 2 grad u_i . sum V_j grad_i W}",
     "verdict": "misprint in the prefactor: H_bb = sum_j w_ij r_ij^2 is about -d on a lattice, so "
                "H_bb^{-1}/kappa is about -1/4 in 2D; the prefactor that is unity on a lattice "
                "(Section 4.4) is -kappa/H_bb. The second sum uses the same regularised weight "
                "r^2/(r^2+eta^2) as the first, so linear fields give zero to round-off",
     "implemented": "VISC-03 with prefactor -d/H_bb",
     "test": "tests/test_operators.py::test_eq17_prefactor_unity_only_with_minus_kappa_over_H; "
             "tests/test_operators.py::test_visc03_exact_for_linear_fields_on_disordered_particles"},
    {"equation": "Eq. 18", "printed": "grad u_i = sum_j (u_j - u_i) Gamma_ij grad W",
     "verdict": "misprint: the volume V_j = m_j/rho_j is missing (the result would scale with 1/V)",
     "implemented": "operators.gradient(corrected=True) = Gamma_i sum_j V_j (u_j - u_i) grad_i W_ij",
     "test": "tests/test_operators.py::test_corrected_gradient_exact_for_linear_fields"},
    {"equation": "Eq. 19", "printed": "Gamma = [sum_j V_j (x_j - x_i)_b dW_ij/dx_a]^{-1}",
     "verdict": "consistent as printed; we put the pair regularisation r^2/(r^2+eta^2) into its sums "
                "too, so that Gamma and H_bb share one weight and VISC-03 = VISC-04 on a lattice to "
                "round-off (without it VISC-04 stalls at (eta/dx)^2 ~ 2e-4 relative)",
     "implemented": "Gamma_i = -M_i^{-1}, M_i = sum_j w_ij x x^T",
     "test": "tests/test_operators.py::test_visc03_equals_visc04_on_uniform_lattice"},
    {"equation": "Eq. 20", "printed": "2 sum_{i=1}^N V_j u_ij r_ij Gamma_ij grad W/(r^2+eta^2)",
     "verdict": "consistent; the summation index is misprinted (i for j)",
     "implemented": "VISC-04",
     "test": "tests/test_operators.py::test_corrected_models_exact_for_quadratics_on_lattice"},
    {"equation": "Eq. 21", "printed": "Err = (1/M) sum_j |(lap~f - lap f)/lap~f|",
     "verdict": "as printed it is normalised by the numerical value (not the analytic one); "
                "implemented exactly so (err_eq21), beside err_mean_rel normalised by the analytic value",
     "implemented": "analysis.error_norms",
     "test": "tests/test_analysis.py::test_error_norms_normalisations"},
]
