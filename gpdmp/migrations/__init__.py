"""Alembic migrations of the service's database (``gpdmp-service migrate``), shipped as package
data (``gpdmp.migrations``)."""
