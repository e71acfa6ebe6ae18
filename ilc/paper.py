"""The gains printed in the paper (Sec. 4), signs as reconstructed in docs/theory.md §6.

Reference data for tests and for comparison tables; the rig designs its own gains.
"""

import numpy as np

# Single polytope over theta in {pi/4, 3pi/4, 5pi/4, 7pi/4}.
K1_SINGLE = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -0.0817]])
K2_SINGLE = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.4525]])

# Quadrant 1, theta in (0, pi/2).
K1_Q1 = np.array([[-0.0809, -0.0809, 0.0], [0.0, 0.0, -0.1618]])
K2_Q1 = np.array([[0.2133, 0.2132, 0.0], [0.0, 0.0, 0.4266]])
# Quadrant 2, theta in (pi/2, pi).
K1_Q2 = np.array([[0.0809, -0.0809, 0.0], [0.0, 0.0, -0.1617]])
K2_Q2 = np.array([[-0.2132, 0.2133, 0.0], [0.0, 0.0, 0.4265]])


def paper_quadrant_gains() -> tuple[np.ndarray, np.ndarray]:
    """K1, K2 for the four quadrants, shape (4, 2, 3).

    The paper prints quadrants 1 and 2; quadrants 3 and 4 follow from the same sign rule
    (first rows carry sign(cos), sign(sin) of the quadrant centre), docs/theory.md §6.
    """
    K1 = np.zeros((4, 2, 3))
    K2 = np.zeros((4, 2, 3))
    k1p, k1t = 0.0809, -0.1618
    k2p, k2t = 0.2133, 0.4266
    for q in range(4):
        c = np.cos((q + 0.5) * np.pi / 2)
        s = np.sin((q + 0.5) * np.pi / 2)
        K1[q] = [[-k1p * np.sign(c), -k1p * np.sign(s), 0.0], [0.0, 0.0, k1t]]
        K2[q] = [[k2p * np.sign(c), k2p * np.sign(s), 0.0], [0.0, 0.0, k2t]]
    return K1, K2
