"""Training on the reduced model: the PPO-Lagrangian trainer (:mod:`.trainer`, its parts built by
:mod:`.building`, batches from :mod:`.collect`), training checkpoints (:mod:`.checkpoint`), the
training run (:mod:`.run`) and certified training (:mod:`.certified`)."""
