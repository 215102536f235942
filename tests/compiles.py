"""Counting XLA compilations in a block of a test (JAX's monitoring events)."""

import contextlib

from jax._src import monitoring

COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"


@contextlib.contextmanager
def count_compiles():
    """``[n]``: XLA compilations inside the block."""
    n = [0]

    def listen(name, secs, **_):
        if name == COMPILE_EVENT:
            n[0] += 1

    monitoring.register_event_duration_secs_listener(listen)
    try:
        yield n
    finally:
        monitoring.unregister_event_duration_listener(listen)
