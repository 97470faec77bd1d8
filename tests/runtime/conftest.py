"""Runtime tests use the shared fixtures of tests/conftest.py (private domain, localhost)."""
