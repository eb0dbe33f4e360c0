"""The data layer: a package per dataset (``cy101``, ``cereal``, ``bottles``), each with its layout
reader, features, cache or prepare step, datamodule and generator; the modules here are shared and know
no dataset. Nothing here imports the models, tasks or reports."""
