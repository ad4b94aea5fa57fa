"""drrl_core: the simulated teleoperation loop of DR-RL (no web code here)."""

__version__ = "0.1.0"
