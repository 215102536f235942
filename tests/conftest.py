"""Test configuration: two CPU devices (to exercise the sharded path) and 64-bit JAX enabled,
so that float32 and float64 variants can both be tested. Engine code always uses explicit
dtypes, so enabling x64 changes nothing for float32 inputs."""

import jax

jax.config.update("jax_num_cpu_devices", 2)
jax.config.update("jax_enable_x64", True)
