"""The synthetic making-cereal generator: scenes, scripted performances, tracks and their sounds."""
