"""Controllers of the push: the sampling MPC through a learned model, and the HMA controller."""
