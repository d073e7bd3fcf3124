"""gpdmp numerical core."""
