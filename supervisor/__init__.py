"""rl-supervisor: the companion-computer daemon, its policy runtime, and (in ``learning``) training."""

__version__ = "0.1.0"
