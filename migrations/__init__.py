"""Alembic migrations for the feedback server database."""
