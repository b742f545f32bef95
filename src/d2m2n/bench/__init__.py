"""Benchmarks run through ``d2m2n bench``: each measures ours and its reference in the same run."""
