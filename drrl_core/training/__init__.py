"""Training of the learned parts: the LSTM estimator, DR-RL's residual and PMDC's gains.

``banks`` (solved IK paths), ``env`` (the gym environment over the benchmark's loop),
``run`` (folder, log, clock, best, ship), ``sac`` (SB3's SAC with checkpoints and validation)
and one module per trainer. Nothing deployed imports this package: a controller runs
without gymnasium or Stable-Baselines3.
"""
