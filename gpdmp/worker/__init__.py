"""gpdmp learning worker."""
