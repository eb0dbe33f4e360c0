"""Bottle contents (paper 001): 6 s clips of 4 manipulation actions per content x fill x trial."""
