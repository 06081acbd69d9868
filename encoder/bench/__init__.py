"""Benchmarks of the encoder: run with `python -m instantxr.encoder.bench.NAME`."""
