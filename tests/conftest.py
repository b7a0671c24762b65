"""Shared test settings."""

import os

from hypothesis import settings

# CI explores the same examples on every run (a failure there is reproducible); developers
# get fresh random examples each run.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


def pytest_collection_modifyitems(config, items):
    """Run the files that hold long validations first (a stable sort: each file's tests stay
    together and in their order). Under pytest-xdist each file goes to one worker; started
    first, the longest files end while the short ones fill the other worker, instead of one
    worker starting a long file when the other has nothing left."""
    long_files = {item.path for item in items if item.get_closest_marker("validate")}
    items.sort(key=lambda item: item.path not in long_files)
