"""slam: see README."""
