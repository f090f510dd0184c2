"""ACCEL's level mutator (``zone.envs.maze.mutations``): how far a mutant is from its parent,
that every mutant is a valid level with the agent untouched, that the edit kinds are drawn
uniformly, the edge cases of crowded mazes, and (where jaxued is installed) the same distribution
of changes as jaxued's ``make_level_mutator_minimax``.

Parents are domain randomisation's levels (the editor's rules on uniformly random cells), all in
one batch, so each ``num_edits`` compiles once."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zone.envs.maze.editor import Editor
from zone.envs.maze.level import Level
from zone.envs.maze.mutations import NUM_EDITS, Edit, mutate

# Domain randomisation's levels: a 13x13 interior, 25 wall placements.
H, W, DR_WALLS = 13, 13, 25
# Mutations per check: the shares below are then within about 0.008 (one standard error) of
# their expectations, so the tolerances sit at about four standard errors.
N = 4096
SHARE_TOL = 0.035
# Standard errors two sample means may differ by before a comparison fails.
MAX_SE = 5
# Free cells besides the goal's and the agent's in the crowded maze with a little room.
ROOM = 4


@partial(jax.jit, static_argnames="num_edits")
def mutate_batch(key: jax.Array, levels: Level, num_edits: int) -> Level:
    """Each level of a batch mutated with its own key."""
    keys = jax.random.split(key, levels.goal_pos.shape[0])
    return jax.vmap(partial(mutate, num_edits=num_edits))(keys, levels)


def tile(level: Level, n: int = N) -> Level:
    """n copies of one level, as a batch."""
    return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n,) + x.shape), level)


def crowded(room: int) -> Level:
    """A 13x13 interior of walls but the goal's cell (0, 0), the agent's (1, 0), and ``room``
    cells at the start of the bottom row."""
    walls = np.ones((H, W), bool)
    walls[0, :2] = False
    walls[H - 1, :room] = False
    return Level.create(walls, (0, 0), (1, 0), 2)


def changes(parents: Level, mutants: Level):
    """Per mutant: walls added, walls removed (int arrays) and whether the goal moved (bool)."""
    before, after = np.asarray(parents.wall_map), np.asarray(mutants.wall_map)
    added = (~before & after).sum(axis=(1, 2))
    removed = (before & ~after).sum(axis=(1, 2))
    moved = np.any(np.asarray(parents.goal_pos) != np.asarray(mutants.goal_pos), axis=1)
    return added, removed, moved


def validate_all(levels: Level) -> None:
    """``Level.validate`` on every level of a batch."""
    walls, goals, agents, dirs = (np.asarray(a) for a in
                                  (levels.wall_map, levels.goal_pos, levels.agent_pos,
                                   levels.agent_dir))
    for i in range(len(walls)):
        Level(wall_map=walls[i], goal_pos=goals[i], agent_pos=agents[i],
              agent_dir=dirs[i]).validate()


@pytest.fixture(scope="module")
def parents() -> Level:
    editor = Editor(H, W, DR_WALLS)

    @jax.jit   # one compilation instead of many small eager ones
    def build(key):
        cells_key, build_key = jax.random.split(key)
        cells = jax.random.randint(cells_key, (N, editor.num_steps), 0, editor.num_cells)
        return jax.vmap(editor.build)(jax.random.split(build_key, N), cells)

    return build(jax.random.PRNGKey(0))


@pytest.fixture(scope="module")
def mutants(parents):
    """num_edits -> the parents' mutants."""
    return {n: mutate_batch(jax.random.PRNGKey(n + 1), parents, num_edits=n)
            for n in (0, 1, NUM_EDITS)}


# -- how far a mutant is from its parent ------------------------------------------------------


def test_no_edits_return_the_parent(parents, mutants):
    for field in ("wall_map", "goal_pos", "agent_pos", "agent_dir"):
        np.testing.assert_array_equal(getattr(mutants[0], field), getattr(parents, field))


@pytest.mark.parametrize("num_edits", [1, NUM_EDITS])
def test_mutants_differ_by_at_most_num_edits(parents, mutants, num_edits):
    added, removed, moved = changes(parents, mutants[num_edits])
    distance = added + removed + moved
    assert distance.max() <= num_edits
    # Some mutant uses every edit (for 5 edits about 1 in 40 does): edits are not lost.
    assert distance.max() == num_edits


def test_negative_num_edits_is_refused():
    with pytest.raises(ValueError, match="num_edits"):
        mutate(jax.random.PRNGKey(0), crowded(ROOM), -1)


# -- validity ---------------------------------------------------------------------------------


@pytest.mark.parametrize("case", ["dr-1", "dr-5", "no-room-1", "no-room-5", "room-5"])
def test_mutants_are_valid_and_the_agent_stays(parents, mutants, case):
    source, num_edits = case.rsplit("-", 1)
    num_edits = int(num_edits)
    if source == "dr":
        before, after = parents, mutants[num_edits]
    else:
        before = tile(crowded(0 if source == "no-room" else ROOM))
        after = mutate_batch(jax.random.PRNGKey(7), before, num_edits=num_edits)
    validate_all(after)   # in bounds, goal and agent on free cells and distinct
    np.testing.assert_array_equal(after.agent_pos, before.agent_pos)
    np.testing.assert_array_equal(after.agent_dir, before.agent_dir)
    assert after.goal_pos.dtype == before.goal_pos.dtype == jnp.int32


def test_a_goal_with_no_free_cell_stays():
    # Only the goal's and the agent's cells are free: a goal move has nowhere to go, and a flip
    # can only open a wall (the goal's and agent's cells are never flipped).
    before = tile(crowded(0))
    added, removed, moved = changes(before, mutate_batch(jax.random.PRNGKey(3), before,
                                                         num_edits=1))
    assert not moved.any()
    assert added.sum() == 0
    assert removed.max() == 1
    assert abs(removed.mean() - 1 / len(Edit)) < SHARE_TOL


def test_the_goal_moves_uniformly_over_the_free_cells():
    before = tile(crowded(ROOM))
    after = mutate_batch(jax.random.PRNGKey(4), before, num_edits=1)
    _, _, moved = changes(before, after)
    assert abs(moved.mean() - 1 / len(Edit)) < SHARE_TOL
    goals = np.asarray(after.goal_pos)[moved]
    np.testing.assert_array_equal(goals[:, 1], H - 1)   # only into the room
    shares = np.bincount(goals[:, 0], minlength=ROOM) / len(goals)
    np.testing.assert_allclose(shares, 1 / ROOM, atol=2 * SHARE_TOL)


def test_a_level_with_no_other_cell_never_changes():
    # A 1x2 interior: nothing may be flipped and the goal has nowhere to go.
    level = Level.from_str("G>")
    after = jax.jit(mutate, static_argnums=2)(jax.random.PRNGKey(5), level, NUM_EDITS)
    assert after.to_str() == "G>"


# -- the distribution of edits ----------------------------------------------------------------


def test_each_edit_kind_is_a_third(parents, mutants):
    added, removed, moved = changes(parents, mutants[1])
    flipped = (added + removed) == 1
    unchanged = (added + removed == 0) & ~moved
    # One edit is exactly one of: a flip (one cell, goal kept), a goal move (walls kept), nothing.
    assert np.all(flipped.astype(int) + moved + unchanged == 1)
    for share in (flipped.mean(), moved.mean(), unchanged.mean()):
        assert abs(share - 1 / len(Edit)) < SHARE_TOL
    # The flipped cell is uniform over all cells but the goal's and the agent's, so it was a
    # wall as often as the parents' walls fill those cells (a rule that only adds walls, or
    # only flips free cells, fails here).
    walls = np.asarray(parents.wall_map).sum(axis=(1, 2))[flipped]
    expected = np.mean(walls / (H * W - 2))
    assert abs(removed[flipped].mean() - expected) < SHARE_TOL


def test_five_edits_change_what_the_rule_expects(parents, mutants):
    added, removed, moved = changes(parents, mutants[NUM_EDITS])
    # The goal moves unless no edit is a goal move (it rarely moves back to its own cell).
    assert abs(moved.mean() - (1 - (1 - 1 / len(Edit)) ** NUM_EDITS)) < SHARE_TOL
    # A third of the edits flip a cell (two flips of one cell, about 1 in 170, cancel).
    assert abs((added + removed).mean() - NUM_EDITS / len(Edit)) < 2 * SHARE_TOL


# -- against jaxued ---------------------------------------------------------------------------


def test_same_distribution_as_jaxued(parents, mutants, monkeypatch):
    util = pytest.importorskip("jaxued.environments.maze.util")
    from jaxued.environments.maze import Level as JaxuedLevel

    # jaxued 0.0.1 (PyPI) calls ``jax.tree_map``, an alias newer jax removed (its repository
    # has since moved to ``jax.tree_util.tree_map``).
    monkeypatch.setattr(jax, "tree_map", jax.tree_util.tree_map, raising=False)

    reference = util.make_level_mutator_minimax(NUM_EDITS)

    @jax.jit
    def mutate_reference(key, walls, goals, agents, dirs):
        # jaxued's levels carry uint32 positions, a uint8 direction and their size.
        def one(k, wall_map, goal, agent, direction):
            level = JaxuedLevel(wall_map, goal.astype(jnp.uint32), agent.astype(jnp.uint32),
                                direction.astype(jnp.uint8), W, H)
            out = reference(k, level, NUM_EDITS)
            return out.wall_map, out.goal_pos.astype(jnp.int32), out.agent_pos.astype(jnp.int32)

        # lax.map, not vmap: batching jaxued's conditionals doubles the compilation time.
        return jax.lax.map(lambda args: one(*args),
                           (jax.random.split(key, walls.shape[0]), walls, goals, agents, dirs))

    walls, goals, agents = mutate_reference(jax.random.PRNGKey(11), parents.wall_map,
                                            parents.goal_pos, parents.agent_pos,
                                            parents.agent_dir)
    theirs = Level(wall_map=walls, goal_pos=goals, agent_pos=agents, agent_dir=parents.agent_dir)
    np.testing.assert_array_equal(agents, parents.agent_pos)

    ours_added, ours_removed, ours_moved = changes(parents, mutants[NUM_EDITS])
    ref_added, ref_removed, ref_moved = changes(parents, theirs)
    # Means of each kind of change, within MAX_SE standard errors: a rule with other edit
    # odds, one edit fewer, or flips of only free cells misses by 7 to 20 of them.
    for ours, ref in ((ours_moved, ref_moved), (ours_added, ref_added),
                      (ours_removed, ref_removed)):
        standard_error = np.sqrt((ours.var() + ref.var()) / N)
        assert abs(ours.mean() - ref.mean()) < MAX_SE * standard_error
    # And the whole histogram of cells changed, within a total variation distance (same-rule
    # samples measure about 0.025 apart, those wrong rules 0.15 or more).
    bins = NUM_EDITS + 1
    ours = np.bincount(ours_added + ours_removed, minlength=bins) / N
    ref = np.bincount(ref_added + ref_removed, minlength=bins) / N
    assert 0.5 * np.abs(ours - ref).sum() < 2 * SHARE_TOL
