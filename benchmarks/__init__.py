"""leakgym's benchmark scripts and the renderer of their result files (``python -m benchmarks.report``)."""
