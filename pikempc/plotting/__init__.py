"""Top layer: figures built from result objects (matplotlib is imported inside the functions)."""
