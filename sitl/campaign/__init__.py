"""sitl-batch: the paper's experiments and Monte Carlo campaigns: batch runs, metrics, the steady-state bounds, figures, parameter sweeps, chunks on dask.distributed, and the CLI."""
