"""Shared checks of the ``rabrl`` command line's output, and the small scenario the CLI tests
run on (one shape for all of them, so XLA compiles once)."""

import numpy as np

import rabrl_jax as rj
from rabrl_jax.scenarios import Scenario, TestCase, save_scenario


def one_error_line(capsys, command):
    """The single stderr line ``rabrl COMMAND: error: ...`` of the last command run."""
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(f"rabrl {command}: error: ")
    return err[0]


def write_tiny_scenario(d):
    """7 x 10: asphalt rows 1-2, a mud block rows 3-6 cols 3-6, grass elsewhere; one
    demonstration along row 1, one from (3, 0) to (3, 9) that takes the road around the mud.
    Written to the folder ``d``, which is returned."""
    lab = np.zeros((7, 10), int)
    lab[1:3, :] = 1
    lab[3:7, 3:7] = 2
    pas = np.ones(lab.shape, bool)
    pas[0, 0] = False
    mdp = rj.GridMDP(np.eye(3)[lab], pas, resolution=0.5, origin=(2.0, 1.0))
    demos = (
        rj.Demonstration([(1, c) for c in range(10)]),
        rj.Demonstration([(3, 0), (2, 1)] + [(2, c) for c in range(2, 9)] + [(3, 9)]),
    )
    scen = Scenario(
        "tiny", ("grass", "asphalt", "mud"), mdp, demos, (TestCase("T1", (3, 0), (3, 9)),), "mud"
    )
    save_scenario(scen, d)
    return d
