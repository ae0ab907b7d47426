import numpy as np
import pytest

from fieldcal.model import AccelModel

G = 9.80665


@pytest.fixture
def truth() -> AccelModel:
    return AccelModel(bias=[0.25, -0.15, 0.35], scale=[1.01, 0.985, 1.02],
                      alpha=np.radians(0.5), beta=np.radians(-0.3), gamma=np.radians(0.8))


def sphere(n: int, rng: np.random.Generator) -> np.ndarray:
    u = rng.normal(size=(n, 3))
    return u / np.linalg.norm(u, axis=1, keepdims=True)
