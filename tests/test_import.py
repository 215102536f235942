"""Import smoke test: the public API is there, one name per line in __all__."""

import rabrl_jax


def test_public_api():
    for name in rabrl_jax.__all__:
        assert hasattr(rabrl_jax, name), name
    for name in [
        "GridMDP",
        "Demonstration",
        "log_likelihood",
        "expected_feature_counts",
        "RewardSpace",
        "priors",
        "discrete_posterior",
        "risk_averse_weights",
    ]:
        assert name in rabrl_jax.__all__


def test_import_does_not_start_the_jax_backend():
    """So that rabrl_jax.use_host_devices() still works after ``import rabrl_jax``."""
    import subprocess
    import sys

    code = (
        "import rabrl_jax, jax; rabrl_jax.use_host_devices(3); import rabrl_jax.cli; "
        "rabrl_jax.cli.build_parser(); print(len(jax.devices()))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "3"


def test_each_name_is_what_its_module_defines():
    """The lazy table gives each name the object its module defines (a function named like its
    module, ``costmap`` or ``sweep``, is the function, not the module), and the submodules."""
    import importlib
    import inspect

    for name, module in rabrl_jax._EXPORTS.items():
        loaded = importlib.import_module(module)
        want = loaded if name in rabrl_jax._SUBMODULES else getattr(loaded, name)
        assert getattr(rabrl_jax, name) is want, name
        assert inspect.ismodule(want) == (name in rabrl_jax._SUBMODULES), name
    assert callable(rabrl_jax.costmap) and callable(rabrl_jax.sweep)
