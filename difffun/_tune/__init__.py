"""Tuning motion laws by gradient descent through the solve (optax)."""
