"""The synthetic bottle generator: robot motion, particle and liquid sounds through the bottle's modes."""
