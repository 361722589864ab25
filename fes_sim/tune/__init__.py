"""``fes-tune``: a strategy's options tuned on the emulated patient (Optuna study, Dask trials)."""
