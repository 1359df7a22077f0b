"""Batch runs: sweep specifications, the dask.distributed runner and the report."""
