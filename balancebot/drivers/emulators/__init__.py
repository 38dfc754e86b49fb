"""Loopback emulators of the devices, for dry runs and tests."""
