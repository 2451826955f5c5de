"""retarget: see README."""
