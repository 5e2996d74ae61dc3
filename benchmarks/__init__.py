"""The performance benchmarks of issue 8 (`suite.py`), outside the library package.

Run them with `udeslung bench` from a source checkout (`pip install -e .`); see
`docs/benchmarks.md` for the latest figures.
"""
