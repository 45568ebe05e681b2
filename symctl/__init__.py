"""symctl: symbolic control with sound grid abstractions, worst-case optimal
reach-avoid controllers, and obstacle insertion into operating controllers."""

__version__ = "0.1.0"
