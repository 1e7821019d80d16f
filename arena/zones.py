"""The paper's 6 x 6 field zones and the three thirds, in a team's frame.

The field (inside the lines, goals excluded) is cut into `ZONES_X` equal columns along x and
`ZONES_Y` equal rows along y. Zones are numbered in the frame of the team they are counted
for (it attacks +x): column 0 is next to its own goal, column 5 next to the opponent's; row 0
is at -y. Zone index = column * ZONES_Y + row, so index 0 is the team's own corner at -y and
35 the opponent's corner at +y. Positions on or past a line fall in the nearest zone.
The thirds are columns {0, 1}, {2, 3} and {4, 5}: defensive, middle, attacking.
"""

from __future__ import annotations

import numpy as np

from arena.config import ArenaConfig

ZONES_X = 6
ZONES_Y = 6
N_ZONES = ZONES_X * ZONES_Y
THIRDS = ("defensive", "middle", "attacking")


def zone_column_row(
    x: np.ndarray | float, y: np.ndarray | float, cfg: ArenaConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Zone column and row of team-frame positions (arrays of ints)."""
    col = np.floor((np.asarray(x) + cfg.half_length_m) / cfg.field_length_m * ZONES_X)
    row = np.floor((np.asarray(y) + cfg.half_width_m) / cfg.field_width_m * ZONES_Y)
    col = np.clip(col, 0, ZONES_X - 1).astype(np.int64)
    row = np.clip(row, 0, ZONES_Y - 1).astype(np.int64)
    return col, row


def zone_index(x: np.ndarray | float, y: np.ndarray | float, cfg: ArenaConfig) -> np.ndarray:
    """Zone index (column * 6 + row) of team-frame positions."""
    col, row = zone_column_row(x, y, cfg)
    return col * ZONES_Y + row


def zone_centroid(index: int | np.ndarray, cfg: ArenaConfig) -> np.ndarray:
    """Team-frame (x, y) centre of zone `index`; shape (..., 2)."""
    index = np.asarray(index)
    if np.any((index < 0) | (index >= N_ZONES)):
        raise ValueError(f"zone index must be 0..{N_ZONES - 1}")
    col, row = np.divmod(index, ZONES_Y)
    x = (col + 0.5) * cfg.field_length_m / ZONES_X - cfg.half_length_m
    y = (row + 0.5) * cfg.field_width_m / ZONES_Y - cfg.half_width_m
    return np.stack([x, y], axis=-1)


def third_index(x: np.ndarray | float, cfg: ArenaConfig) -> np.ndarray:
    """0 (defensive), 1 (middle) or 2 (attacking) for team-frame x."""
    col, _ = zone_column_row(x, 0.0, cfg)
    return col // (ZONES_X // 3)
