"""Tests of jenga_core.control."""
