"""Floor 5, the figures (the only wing that imports matplotlib)."""
