"""Shared test settings."""

import os

from hypothesis import settings

# CI explores the same examples on every run (a failure there is reproducible); developers
# get fresh random examples each run.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")
