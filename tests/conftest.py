"""Shared test setup.

JAX's persistent compilation cache is switched on at import so that re-runs of the suite reuse
compiled programs (set ZONE_JAX_CACHE to move the cache). Fixtures can be added below.
"""

import os

import jax

jax.config.update(
    "jax_compilation_cache_dir",
    os.environ.get("ZONE_JAX_CACHE", os.path.expanduser("~/.cache/zone/jax")),
)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
