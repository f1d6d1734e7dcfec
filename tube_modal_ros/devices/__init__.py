"""Simulated bench devices: amplifier, capacitive sensor and streaming plant."""
