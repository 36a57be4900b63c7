"""Feedback server: FastAPI app, database, API contract, array format and HTTP client."""
