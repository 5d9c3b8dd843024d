"""The robot interface, its driver registry and the emulated rig (see README.md here)."""
