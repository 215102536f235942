"""Scenarios: the containers, the file format and the built-in village (§8)."""

from rabrl_jax.scenarios.builtins import BUILTIN_SCENARIOS
from rabrl_jax.scenarios.loader import load_scenario, save_scenario
from rabrl_jax.scenarios.types import Scenario, TestCase

__all__ = ["BUILTIN_SCENARIOS", "Scenario", "TestCase", "load_scenario", "save_scenario"]
