"""The engine: grid MDP, soft value iteration, priors, exact posterior, selection, MCMC, sweeps.

The engine imports nothing from the navigation layer (:mod:`rabrl_jax.nav`,
:mod:`rabrl_jax.scenarios`, :mod:`rabrl_jax.experiments`) or the CLI.
"""
