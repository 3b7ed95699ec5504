"""imulog.viewers."""
