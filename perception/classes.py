"""Ground-truth class set shared by the renderer, the simulator and the experiments.

The six classes of the source's simulator experiments (§9.3). The first three are
terrains that a robot can drive on and that demonstrations traverse.
"""

from __future__ import annotations

GRASS = 0
GRAVEL = 1
ROAD = 2
SKY = 3
BUILDING = 4
UNLABELED = 5

CLASS_NAMES: tuple[str, ...] = ("grass", "gravel", "road", "sky", "building", "unlabeled")
"""Names of the ground-truth classes, indexed by class id."""

TERRAIN_CLASSES: tuple[int, ...] = (GRASS, GRAVEL, ROAD)
"""Class ids of the drivable terrains, in terrain-index order (terrain ``j`` is class ``j``)."""

N_CLASSES = len(CLASS_NAMES)
