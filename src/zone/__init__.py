"""zone: teacher-student curriculum generation with the ZONE techniques (REJECT, GRAD)."""

import os

__version__ = "0.1.0"


def enable_compilation_cache() -> None:
    """JAX's persistent compilation cache: a second run of the same program skips compiling.

    The cache lives in ``$ZONE_JAX_CACHE`` (default ``~/.cache/zone/jax``); the command line and
    the test suite both switch it on here. It keeps the programs that took at least
    ``$ZONE_JAX_CACHE_MIN_SECONDS`` (default 0.5) to compile: a real run's few big ones. The
    tests' ``zone`` processes set 0, since their tiny runs are thousands of small programs.
    """
    import jax

    jax.config.update("jax_compilation_cache_dir",
                      os.environ.get("ZONE_JAX_CACHE", os.path.expanduser("~/.cache/zone/jax")))
    jax.config.update("jax_persistent_cache_min_compile_time_secs",
                      float(os.environ.get("ZONE_JAX_CACHE_MIN_SECONDS", "0.5")))
