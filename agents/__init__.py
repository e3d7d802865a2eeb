"""Residual reinforcement learning on top of the cascade: CoopImpedanceResidual-v2 (residual_env), the
model-mismatch suite (mismatch), stable-baselines3 training (train) and evaluation (evaluate)."""
