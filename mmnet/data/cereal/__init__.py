"""Making cereal (Pieropan et al. 2014): subjects' recordings, 4-channel audio + object poses + labels."""
