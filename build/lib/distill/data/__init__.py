"""Data: the frame store, the synthetic world, converters, datasets and hybrid targets."""
