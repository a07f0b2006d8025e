"""Data generation: scripted and noisy Meta-World episodes, rendered offscreen."""
