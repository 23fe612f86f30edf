"""The layout of the arrays the compiled passes share with Python: the parameter array
(built by sphcli.model) and the rows of the per-particle aux array (filled by eos_pass).
Plain integers, imported by the template, so numba freezes them as constants."""

# The params array (built by sphcli.model).
(P_MASS, P_INV_H, P_H2, P_WNORM, P_GNORM, P_ALPHA_C0_H, P_ETA2, P_NU2, P_NUD, P_KNEAR,
 P_KNN, P_D0, P_RHO_AMB, P_GAIN, P_PB) = range(15)
N_PARAMS = 15

# Rows of the per-particle aux array filled by eos_pass.
AUX_PR2, AUX_P, AUX_INV_RHO, AUX_PNEAR, AUX_PNN, AUX_DRHO = range(6)
N_AUX = 6
