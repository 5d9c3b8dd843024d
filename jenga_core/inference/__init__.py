"""Inference over the concept of the block being pushed, from the push's noisy observations."""
