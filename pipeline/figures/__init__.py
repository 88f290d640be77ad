"""Figures, drawn from stored datasets alone (no core module is imported here)."""
