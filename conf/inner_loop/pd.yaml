# PD pitch loop (SPEC §3): K_p = J omega_n^2, K_d = 2 J zeta omega_n; filter T_f = 0.1 s.
omega_n: 6.0
zeta: 0.7
time_constant: 0.1
reset_mode: hold
