"""Sensor and robot drivers: wire protocols, the receivers the loop polls, loopback emulators."""
