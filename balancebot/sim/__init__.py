"""Simulated experiment: virtual subjects, the simulated person and the PyBullet plant."""
