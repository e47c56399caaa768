"""Benchmarks: dataset builders (bench.datasets), the harness (bench.run, bench.run_all) and
the component benchmarks. Not part of the packaged extension."""
