# PID Lagrangian (Stooke, Achiam & Abbeel 2020).
mode: pid
lr_up: null
kp: 1.0
ki: 0.1
kd: 0.5
ema_alpha_p: 0.5
ema_alpha_d: 0.5
