"""Shared test setup: JAX's persistent compilation cache, so re-runs reuse compiled programs
(set ZONE_JAX_CACHE to move the cache). The tests cache every program, however quickly it
compiles: the suite compiles thousands of small ones, which the command line's threshold leaves
out."""

import jax

from zone import enable_compilation_cache

enable_compilation_cache()
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
