"""Concepts learned from exploration: features, the Dirichlet-process mixture, naming, checks."""
