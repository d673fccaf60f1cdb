"""Fast engines: the whole sampled-data loop compiled with numba, and a batched engine."""
