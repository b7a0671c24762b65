"""Readers of what a matplotlib axes draws, for the figure tests."""

import numpy as np


def band(coll):
    """(x, low, high) of a fill_between band: per distinct x, the lowest and highest y of its
    outline."""
    v = np.concatenate([p.vertices for p in coll.get_paths()])
    v = v[np.isfinite(v).all(axis=1)]
    x = np.unique(v[:, 0])
    lo = np.array([v[v[:, 0] == xi, 1].min() for xi in x])
    hi = np.array([v[v[:, 0] == xi, 1].max() for xi in x])
    return x, lo, hi
