"""imulog.recorder."""
