"""Identification: excitation signals and frequency-response estimation per section."""
