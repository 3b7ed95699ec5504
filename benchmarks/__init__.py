"""imulog's benchmark harness (not a test suite): ``python -m benchmarks [--quick]``."""
