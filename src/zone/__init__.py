"""zone: teacher-student curriculum generation with the ZONE techniques (REJECT, GRAD)."""

import importlib
import importlib.abc
import importlib.util
import os
import sys
import warnings

__version__ = "0.1.0"

# Modules that moved when the package was laid out by job (0.1 -> 0.2), importable under their
# old names for one release, with a warning that names the new one.
MOVED_MODULES = {
    "zone.ppo": "zone.learners.ppo",
    "zone.rollout": "zone.learners.rollout",
    "zone.lstm": "zone.nets.lstm",
    "zone.mlp": "zone.nets.mlp",
    "zone.curriculum": "zone.curricula.on_policy",
    "zone.goal_curriculum": "zone.curricula.goal_lists",
    "zone.domain_curriculum": "zone.curricula.off_policy_goals",
    "zone.domain_goalgan": "zone.curricula.goal_rounds",
}


class _MovedModuleFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Imports an old module name as the module it moved to (the same module object, so its
    classes and functions are the new module's own)."""

    def find_spec(self, name, path=None, target=None):
        if name in MOVED_MODULES:
            return importlib.util.spec_from_loader(name, self)
        return None

    def create_module(self, spec):
        warnings.warn(f"{spec.name} moved to {MOVED_MODULES[spec.name]}; the old name goes in the "
                      f"next release", DeprecationWarning, stacklevel=2)
        return importlib.import_module(MOVED_MODULES[spec.name])

    def exec_module(self, module):
        """Nothing to run: the module is the new one, already imported."""


sys.meta_path.append(_MovedModuleFinder())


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
