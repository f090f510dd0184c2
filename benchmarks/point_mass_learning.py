"""Does the point-mass student learn at the ``cpu`` preset? Trains PAIRED on the point mass
(``zone train --algo paired --world point-mass --preset cpu``: 60 rounds of 8 goals) and prints,
at every evaluation, the protagonist's in-domain and out-of-domain success (deterministic action,
10 episodes per test case), next to a uniformly random policy's on the same test cases (100
episodes per case).

    python benchmarks/point_mass_learning.py [--run-dir /tmp/point-mass-learning] [--seed 0]
"""

from __future__ import annotations

import argparse
import functools
import shutil
import time
from pathlib import Path

import jax
import jax.numpy as jnp
from flax import struct

from zone import enable_compilation_cache
from zone.bench import machine
from zone.evaluate import domain_evaluation
from zone.run.config import preset, replace_nested
from zone.run.files import MetricsLog
from zone.run.factory import domain_world
from zone.run.train import Trainer

RANDOM_EPISODES = 100


@struct.dataclass
class UniformPolicy:
    """Actions uniform on [-1, 1]^A, whatever the observation (as ``zone.evaluate`` reads a
    policy: indexable, ``sample(seed)``)."""

    shape: tuple = struct.field(pytree_node=False)

    def __getitem__(self, index) -> "UniformPolicy":
        return UniformPolicy(jax.eval_shape(lambda: jnp.zeros(self.shape)[index]).shape)

    def sample(self, seed: jax.Array) -> jax.Array:
        return jax.random.uniform(seed, self.shape, minval=-1.0, maxval=1.0)


@functools.lru_cache(maxsize=None)
def uniform_apply(action_dim: int):
    """A policy network's apply function that acts uniformly at random (one per action size,
    so that the compiled evaluation is shared)."""
    def apply(params, obs, first, carry):
        del params, first
        return UniformPolicy(obs.shape[:-1] + (action_dim,)), None, carry

    return apply


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run-dir", type=Path, default=Path("/tmp/point-mass-learning"))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    enable_compilation_cache()
    print(f"machine: {machine()}")
    config = replace_nested(preset("cpu", "paired", "point-mass"),
                            {"seed": args.seed, "tensorboard": False})
    world = domain_world(config)
    random = domain_evaluation(jax.random.PRNGKey(args.seed), None,
                               uniform_apply(world.action_space.shape[0]), world,
                               RANDOM_EPISODES, greedy=False)
    print(f"uniformly random policy ({RANDOM_EPISODES} episodes per case): in-domain success "
          f"{random['eval/in/success']:.2f}, out-of-domain {random['eval/ood/success']:.2f}")
    shutil.rmtree(args.run_dir, ignore_errors=True)
    started = time.perf_counter()
    Trainer(config, args.run_dir, progress=False).run()
    minutes = (time.perf_counter() - started) / 60
    for row in MetricsLog(args.run_dir / "metrics.jsonl").read():
        if "eval/in/success" in row:
            print(f"round {row['update']:3d}, {row['env_steps']:7,d} protagonist steps: "
                  f"in-domain success {row['eval/in/success']:.2f}, "
                  f"out-of-domain {row['eval/ood/success']:.2f} "
                  f"(return {row['eval/in/return']:.1f} / {row['eval/ood/return']:.1f})")
    print(f"{config.rounds} rounds in {minutes:.1f} min (evaluations included)")


if __name__ == "__main__":
    main()
