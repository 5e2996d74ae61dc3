"""The performance benchmarks of udeslung, outside the library package.

Run the suite from a checkout: `python -m benchmarks --out bench.json [--doc
docs/benchmarks.md]` (`__main__.py`; `--help` for its options). The installed package
never imports this one. The suite's modules:

- `config`: the sizes of a run (`BenchConfig`; `FULL`, `QUICK`, `TINY`) and `SECTIONS`;
- `_timing`: how it measures (`time_call`, `time_interleaved`, `CompileCounter`,
  `machine_info`, `fit_exponent`, `jsonable`);
- `problems`: what it times (`paper_problem`, the NumPy baseline `NumpyPaperModel`,
  the sweeps' problems);
- one module per section: `forward`, `gradient`, `training`, `sweep` (with
  `stragglers` and `sharding`), `scaling`, `compile_times`, `peers` (the PyTorch peers,
  their model in the JAX-free `_torch_model`);
- `runner` (`run_benchmarks`) and `report` (the Markdown page from the JSON result,
  with the prose of `notes.md` and `bounds.md`).

Scripts beside it measure what bounds the figures, outside the suite: `loops`,
`kernels`, `stage_loop`, `constraint_solves` (each `python -m benchmarks.<name>`),
`speedup` (one run's figures against another's), `gpu_peers` (the peers at GPU batch
sizes) and `device_check.sh` (the suite on a GPU machine). `docs/benchmarks.md` has the
latest figures. `terminal` records the live progress bar of `udeslung train` on a
pseudo-terminal (`docs/terminal.md`).
"""
