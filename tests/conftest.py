"""Each dataset's tiny generated data lives beside its tests (``tests/data/<dataset>/fixtures.py``); the
fixtures are registered here so that the task and report tests can use them too."""

pytest_plugins = [
    "tests.data.cy101.fixtures",
    "tests.data.cereal.fixtures",
    "tests.data.bottles.fixtures",
    "tests.data.scenes.fixtures",
]
