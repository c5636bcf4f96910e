"""Benchmarks of std3_jax. Run from the repository root, as `python -m benchmarks.NAME` or
`python benchmarks/NAME.py`; what they share is in `benchmarks._common`;
their raw reports go under `benchmarks/results/NAME/` (benchmarks/README.md)."""
