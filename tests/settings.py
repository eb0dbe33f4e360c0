"""Helpers for tests over settings dataclasses."""

from __future__ import annotations


def another_value(value):
    """Another valid value of a setting: flipped, one more, half, or a threshold where there was none."""
    if value is None:
        return -30.0
    if isinstance(value, bool):
        return not value
    return value + 1 if isinstance(value, int) else value / 2
