"""The navigation layer: costmaps and their nav2 files, planning, path metrics.

Built on the engine (:mod:`rabrl_jax.engine`); never imported by it.
"""
