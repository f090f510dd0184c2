"""Shared test setup: JAX's persistent compilation cache, so re-runs reuse compiled programs
(set ZONE_JAX_CACHE to move the cache)."""

from zone import enable_compilation_cache

enable_compilation_cache()
