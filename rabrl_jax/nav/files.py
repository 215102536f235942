"""Safe reading of the YAML files the library takes (scenarios, costmaps)."""

from __future__ import annotations

from pathlib import Path

import yaml


def read_yaml_mapping(path: Path, expected: str) -> dict:
    """``yaml.safe_load`` of ``path``, which must hold a mapping.

    Args:
      path: an existing file.
      expected: what the mapping is, for the error message (e.g. ``"a mapping of scenario
        fields"``).

    Raises:
      ValueError: naming the file when it is not valid YAML or not a mapping.
    """
    try:
        meta = yaml.safe_load(Path(path).read_text())
    except yaml.YAMLError as e:
        raise ValueError(f"{path}: not valid YAML ({str(e).splitlines()[0]})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: expected {expected}")
    return meta
