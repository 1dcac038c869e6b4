"""Optional RL agents (the ``rl`` extra: stable-baselines3 + torch)."""
