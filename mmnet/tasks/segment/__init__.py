"""Sub-action segmentation of making cereal: the paper's HMMs and neural encoders with sequence heads."""
