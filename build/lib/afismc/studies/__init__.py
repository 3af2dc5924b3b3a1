"""Many runs: sweeps, chunked Parquet studies, tuning, the claims matrix and the readings map."""
