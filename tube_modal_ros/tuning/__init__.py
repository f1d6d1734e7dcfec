"""Tuning: section-gain optimisation (modal actuation) and load balancing."""
