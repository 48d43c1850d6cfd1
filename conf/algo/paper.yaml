# The paper's values (gamma 0.994 and clip 0.05 are the default's too); pair with
# lagrangian=dual_ascent, env=quadrotor_paper, actor=full_range, curriculum=none for the
# paper-faithful run (experiment=paper).
lr: 4.0e-4
critic_lr: 4.0e-4
early_stop: false
