"""LightningModules: one per task family (classify; segment and ground to come)."""
