"""Host devices (engine/devices.py): what a late request is told."""

import warnings

import jax
import pytest

import rabrl_jax as rj


def test_use_host_devices_after_the_backend_started_warns():
    # it returned the number asked for and did nothing, silently
    have = len(jax.local_devices())  # the backend runs now
    with pytest.warns(RuntimeWarning, match=r"already started, with \d+ device\(s\)"):
        assert rj.use_host_devices(have + 1) == have + 1
    assert len(jax.local_devices()) == have
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rj.use_host_devices(have)  # what it has already: nothing to say
