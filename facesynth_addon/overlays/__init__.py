"""Viewport drawing (GPU overlays) of the modal tools; no logic: that is in ``services``."""
