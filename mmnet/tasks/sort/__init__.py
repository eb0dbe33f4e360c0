"""The sorting family (``task=sort``): ground instructions on scenes, listen where looking cannot decide."""
