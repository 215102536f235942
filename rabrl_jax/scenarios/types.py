"""The scenario containers: a map with terrain features, demonstrations and test cases."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from rabrl_jax.engine.demonstrations import Demonstration
from rabrl_jax.engine.mdp import GridMDP

__all__ = ["Scenario", "TestCase"]


@dataclasses.dataclass(frozen=True)
class TestCase:
    """A test start/goal pair.

    Attributes:
      name: e.g. ``"T1"``.
      start: ``(row, col)``.
      goal: ``(row, col)``.
    """

    __test__ = False  # not a pytest class

    name: str
    start: tuple[int, int]
    goal: tuple[int, int]


@dataclasses.dataclass(frozen=True, eq=False)
class Scenario:
    """A map with terrain features, demonstrations and test cases.

    Attributes:
      name: scenario name.
      terrains: ``D`` feature names, in the order of the feature channels.
      mdp: the :class:`rabrl_jax.GridMDP` (features ``[H, W, D]``, passable, resolution,
        origin, connectivity).
      demos: the demonstrations, validated on ``mdp``.
      tests: the test start/goal pairs.
      dangerous: the name of the dangerous terrain, or ``None``.
      files: the files it was read from (the YAML, feature and passable images or arrays,
        demonstrations), resolved; empty for a built-in or one made in Python. Commands
        refuse to write an output over one of them.
    """

    name: str
    terrains: tuple[str, ...]
    mdp: GridMDP
    demos: tuple[Demonstration, ...]
    tests: tuple[TestCase, ...]
    dangerous: str | None
    files: tuple[Path, ...] = ()

    @property
    def dangerous_index(self) -> int | None:
        """Feature index of :attr:`dangerous`, or ``None``."""
        return None if self.dangerous is None else self.terrains.index(self.dangerous)
