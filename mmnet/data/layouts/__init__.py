"""Readers of on-disk dataset layouts. Each turns a folder into an index of immutable recordings."""
