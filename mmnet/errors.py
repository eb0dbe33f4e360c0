"""The error of a config value that cannot work, which the entry points report without a traceback."""


class ConfigError(ValueError):
    """A config value that cannot work, named by its key and with what was expected
    (``cv.folds=[7]: folds [7] do not exist (0..4)``). `mmnet.cli.reported_errors` prints its message
    alone, as it does a `mmnet.data.problems.DatasetError`; a ``ValueError`` of any other kind is a
    fault in mmnet and keeps its traceback."""
