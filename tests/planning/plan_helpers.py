"""Helpers shared by the planning tests."""

import numpy as np


def dense(path: np.ndarray, step: float = 0.005) -> np.ndarray:
    """States along a polyline with no joint moving more than ``step`` between them."""
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, int(np.ceil(np.abs(b - a).max() / step)))
        seg = a + np.linspace(0, 1, n + 1)[1:, None] * (b - a)
        seg[-1] = b
        out.append(seg)
    return np.concatenate(out)
