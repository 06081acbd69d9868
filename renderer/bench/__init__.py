"""Benchmarks: each prints its figures and saves JSON plus a PNG plot, with the machine it ran on."""
