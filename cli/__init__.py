"""imulog.cli."""
