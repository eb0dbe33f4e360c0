"""Generators that write synthetic datasets in the real datasets' on-disk layouts."""
