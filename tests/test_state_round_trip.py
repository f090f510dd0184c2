"""Every loop's state survives a checkpoint, for every entry of the teacher table and every
world it proposes tasks for (``variants.PAIRS``, read from the table, so a new teacher or world
is checked the day it is added): the state ``init`` builds has only arrays, each of one fixed
dtype; one update keeps its tree, shapes and dtypes; and a checkpoint of either, loaded into a
fresh run's template, gives back the same tree, shapes, dtypes and values.

A state that changes dtype under its first update (flax's ``TrainState.create`` leaves ``step``
the Python int 0, an int32 array after a compiled update) can never be resumed: its checkpoint
does not match the template a resumed run builds. That is how PAIRED's runs could not resume.

The state after updates is the trainer's own, from the compiled chunk the variant's golden and
resume checks run (``conftest.py`` runs a variant's checks on one worker, so it compiles once),
for every pair in the exhaustive tier (``-m slow``; by default the maze's resume through both
faults restores such a state); the tree, shapes and dtypes of the state
after one update come from ``jax.eval_shape`` (no compilation) for every pair in both tiers."""

import jax
import numpy as np
import pytest

from variants import PAIRS, tiny
from zone.run.config import to_dict
from zone.run.files import CHECKPOINT_NAME, load_checkpoint, save_checkpoint
from zone.run.train import Trainer, build_curriculum


def described(tree) -> list[tuple[str, tuple, str]]:
    """Each leaf of ``tree`` as (path, shape, dtype)."""
    return [(jax.tree_util.keystr(path), tuple(np.shape(leaf)), str(leaf.dtype))
            for path, leaf in jax.tree_util.tree_leaves_with_path(tree)]


def assert_same_state(restored, saved):
    # The same paths, shapes and dtypes (the tree's static parts, a TrainState's functions,
    # belong to the curriculum that built it and are not saved).
    assert described(restored) == described(saved)
    for (path, a), b in zip(jax.tree_util.tree_leaves_with_path(restored),
                            jax.tree_util.tree_leaves(saved)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b),
                                      err_msg=jax.tree_util.keystr(path))


# Exhaustive tier only: by default the SIGTERM-then-SIGKILL resume of PAIRED+REJECT+GRAD on the
# maze (``test_resume_every_loop.py``) restores a state after updates and continues it to the same
# numbers.
@pytest.mark.slow
@pytest.mark.parametrize("variant", PAIRS, ids=lambda v: v.id)
def test_the_state_after_updates_restores_into_a_fresh_template(variant, tmp_path):
    # tiny's config, the golden and resume checks' too: the same chunk, compiled once where the
    # cache can keep it. The run's last checkpoint is the state after its last update.
    config = tiny(variant)
    trainer = Trainer(config, tmp_path, progress=False)
    trainer.run()
    template = build_curriculum(config).init(jax.random.PRNGKey(config.seed))
    restored, update = load_checkpoint(tmp_path / CHECKPOINT_NAME, template, to_dict(config))
    assert update == config.rounds
    assert_same_state(restored, trainer.state)


@pytest.mark.parametrize("variant", PAIRS, ids=lambda v: v.id)
def test_the_initial_state_is_arrays_of_fixed_dtypes_and_round_trips(variant, tmp_path):
    config = tiny(variant)
    curriculum = build_curriculum(config)
    # Eager, as the trainer builds it: nothing here passes through a compiled function.
    state = curriculum.init(jax.random.PRNGKey(config.seed))
    loose = [jax.tree_util.keystr(path) for path, leaf in jax.tree_util.tree_leaves_with_path(state)
             if not isinstance(leaf, (jax.Array, np.ndarray))]
    assert not loose, f"leaves that are not arrays (their dtype is not fixed): {loose}"
    after = jax.eval_shape(lambda s: curriculum.run(s, num_updates=1)[0], state)
    assert described(after) == described(state), "one update changes the state's arrays"

    save_checkpoint(tmp_path / "checkpoint.zckpt", state, 0, to_dict(config))
    template = build_curriculum(config).init(jax.random.PRNGKey(config.seed + 1))
    restored, _ = load_checkpoint(tmp_path / "checkpoint.zckpt", template, to_dict(config))
    assert_same_state(restored, state)
