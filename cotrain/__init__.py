"""cotrain: see README."""
