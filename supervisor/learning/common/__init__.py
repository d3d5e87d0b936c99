"""What the training algorithms (train, evolve, td3) share, so that none imports another (SB3's `common/`):
the settings base, the PPO-format model file, the actor's flat weights, random paths and their fitness."""
