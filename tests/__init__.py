"""mavp's tests; they mirror src/mavp/ (see tests/conftest.py for the shared fixtures)."""
