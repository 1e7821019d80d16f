"""Shared set-ups for the arena tests."""

import math

import numpy as np

DT = 0.025
ZERO = np.zeros((3, 2))
# world rows blue_0..2, yellow_0..2 (facing their attack directions), parked clear of each
# other, the walls, both goal areas and the ball paths the tests use (all along y ~ 0)
PARKED = np.array(
    [
        [-0.45, -0.50, 0.0],
        [-0.15, -0.50, 0.0],
        [0.15, -0.50, 0.0],
        [-0.45, 0.50, math.pi],
        [-0.15, 0.50, math.pi],
        [0.15, 0.50, math.pi],
    ]
)
