"""gpdmp primitive database service."""
