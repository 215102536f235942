"""Load an ``experiments/NAME.py`` script of the repository checkout as a module.

The experiment scripts live beside the package (``experiments/``), not inside it; an editable
install (``pip install -e .``) keeps them reachable from the ``rabrl`` command.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path


def load_experiment(name: str):
    """The ``experiments/<name>.py`` module of this checkout.

    Raises:
      FileNotFoundError: when the package is not run from a repository checkout.
    """
    path = Path(__file__).resolve().parents[2] / "experiments" / f"{name}.py"
    if not path.is_file():
        raise FileNotFoundError(
            f"the experiment script is not at {path} (install with pip install -e . from a "
            f"repository checkout)"
        )
    mod_name = f"rabrl_experiments_{name}"
    if mod_name in sys.modules:
        return sys.modules[mod_name]
    spec = importlib.util.spec_from_file_location(mod_name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[mod_name] = mod
    spec.loader.exec_module(mod)
    return mod
