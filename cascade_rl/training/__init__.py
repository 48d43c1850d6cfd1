"""Training on the reduced model: networks (:mod:`.models`), policy and checkpoint files
(:mod:`.checkpoint`), the PPO-Lagrangian trainer (:mod:`.trainer`), the training run
(:mod:`.run`) and certified training (:mod:`.certified`)."""
