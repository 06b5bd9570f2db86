"""Geometry providers (layer 2): sensing bias, the MuJoCo provider, MuJoCo's C functions for compiled loops."""
