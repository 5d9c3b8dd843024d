"""Benchmarks behind ``jenga bench``: each returns a typed result with its figures."""
