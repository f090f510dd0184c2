"""zone: teacher-student curriculum generation with the ZONE techniques (REJECT, GRAD)."""

import os

__version__ = "0.1.0"


def enable_compilation_cache() -> None:
    """JAX's persistent compilation cache: a second run of the same program skips compiling.

    The cache lives in ``$ZONE_JAX_CACHE`` (default ``~/.cache/zone/jax``); the command line and
    the test suite both switch it on here.
    """
    import jax

    jax.config.update("jax_compilation_cache_dir",
                      os.environ.get("ZONE_JAX_CACHE", os.path.expanduser("~/.cache/zone/jax")))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
