from __future__ import annotations

import numpy as np
import pytest

from planner.curvilinear import CurvilinearFrame


def disc(center: tuple[float, float], radius: float = 0.2, n: int = 16) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return np.stack([center[0] + radius * np.cos(a), center[1] + radius * np.sin(a)], axis=1)


@pytest.fixture
def straight_frame() -> CurvilinearFrame:
    s = np.linspace(0.0, 40.0, 161)
    return CurvilinearFrame(np.stack([s, np.zeros_like(s)], axis=1))


def s_curve() -> np.ndarray:
    """10 m straight, left quarter circle R=6, right quarter circle R=6, 5 m straight."""
    s = np.linspace(0.0, 10.0, 101)
    a = np.c_[s, 0 * s]
    th = np.linspace(0.0, np.pi / 2, 80)[1:]
    b = np.c_[10 + 6 * np.sin(th), 6 - 6 * np.cos(th)]
    c = np.c_[22 - 6 * np.cos(th), 6 + 6 * np.sin(th)]
    d = np.c_[22 + np.linspace(0.1, 5.0, 50), np.full(50, 12.0)]
    return np.vstack([a, b, c, d])
