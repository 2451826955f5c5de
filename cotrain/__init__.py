"""cotrain/: the XR-2 model (`cotrain.model.XR2`); co-training and the async runtime come next."""
