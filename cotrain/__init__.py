"""cotrain/: the XR-2 model and co-training (not implemented yet)."""
