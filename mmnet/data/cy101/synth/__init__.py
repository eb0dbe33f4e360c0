"""The synthetic CY101 generator: objects, motions, sounds, torques and frames of each behavior."""
