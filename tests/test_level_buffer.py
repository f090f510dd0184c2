"""The PLR level buffer against a plain-Python reference of JaxUED's ``LevelSampler`` rules:
insertion and eviction, the duplicate check, rank and staleness weights, sampling's timestamps
and frequencies, rescoring, and the same results under jit and vmap."""

import operator
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zone.envs.maze.level import Level, index, stack
from zone.teachers import level_buffer as lb

CAPACITY = 6
SIDE = 3
OFFER_LENGTH = 5
DRAWS = 5

insert = jax.jit(lb.insert, static_argnames="duplicate_check")
sample = jax.jit(lb.sample, static_argnames="n")
update = jax.jit(lb.update)


def make_level(ident: int) -> Level:
    """A 3x3 level whose wall map spells ``ident`` in binary: distinct ids, distinct levels."""
    walls = [(ident >> bit) & 1 for bit in range(SIDE * SIDE)]
    return Level.create(np.reshape(walls, (SIDE, SIDE)), (ident % SIDE, 0), (0, SIDE - 1),
                        ident % 4)


def as_tuple(level: Level) -> tuple:
    return (tuple(np.asarray(level.wall_map).ravel().tolist()),
            tuple(np.asarray(level.goal_pos).tolist()),
            tuple(np.asarray(level.agent_pos).tolist()), int(level.agent_dir))


def batch(idents) -> Level:
    return stack([make_level(i) for i in idents])


class Reference:
    """The buffer as Python lists: levels as tuples, float scores, int timestamps."""

    def __init__(self, capacity):
        self.capacity = capacity
        self.levels = [None] * capacity
        self.scores = [0.0] * capacity
        self.max_returns = [0.0] * capacity
        self.timestamps = [0] * capacity
        self.size = 0
        self.episode_count = 0

    def score_weights(self, temperature):
        order = sorted(range(self.size), key=lambda i: -self.scores[i])   # stable: ties by slot
        w = [0.0] * self.capacity
        for rank, slot in enumerate(order, start=1):
            w[slot] = (1.0 / rank) ** (1.0 / temperature)
        total = sum(w)
        return [x / total for x in w] if total else w

    def staleness_weights(self):
        stale = [self.episode_count - self.timestamps[i] if i < self.size else 0
                 for i in range(self.capacity)]
        total = sum(stale)
        if total > 0:
            return [s / total for s in stale]
        return [1.0 / self.size if i < self.size else 0.0 for i in range(self.capacity)]

    def weights(self, temperature, coef):
        return [(1 - coef) * s + coef * t
                for s, t in zip(self.score_weights(temperature), self.staleness_weights())]

    def draw(self, slot):
        self.episode_count += 1
        self.timestamps[slot] = self.episode_count

    def insert(self, level, score, max_return, temperature, coef, duplicate_check):
        if duplicate_check and level in self.levels[:self.size]:
            slot = self.levels.index(level)
            self.scores[slot], self.max_returns[slot] = score, max_return
            self.draw(slot)
            return slot
        if self.size < self.capacity:
            slot = self.size
        else:
            w = self.weights(temperature, coef)
            slot = w.index(min(w))
        taken = self.size < self.capacity or score > self.scores[slot]
        if taken:
            self.levels[slot] = level
            self.scores[slot], self.max_returns[slot] = score, max_return
            self.timestamps[slot] = self.episode_count + 1
            self.size = min(self.size + 1, self.capacity)
        self.episode_count += 1
        return slot if taken else -1

    def update(self, slot, score, max_return):
        self.scores[slot], self.max_returns[slot] = score, max_return


def hand_built(idents, scores, timestamps, episode_count, max_returns=None):
    """The same filled slots as a LevelBuffer (capacity CAPACITY) and as a Reference."""
    max_returns = max_returns or [0.1 * i for i in range(len(idents))]
    ref = Reference(CAPACITY)
    n = len(idents)
    ref.levels[:n] = [as_tuple(make_level(i)) for i in idents]
    ref.scores[:n], ref.max_returns[:n], ref.timestamps[:n] = scores, max_returns, timestamps
    ref.size, ref.episode_count = n, episode_count
    buffer = lb.empty(make_level(0), CAPACITY)
    pad = CAPACITY - n
    buffer = buffer.replace(
        levels=batch(list(idents) + [0] * pad),
        scores=jnp.array(list(scores) + [0.0] * pad, jnp.float32),
        max_returns=jnp.array(list(max_returns) + [0.0] * pad, jnp.float32),
        timestamps=jnp.array(list(timestamps) + [0] * pad, jnp.int32),
        size=jnp.int32(n), episode_count=jnp.int32(episode_count))
    return buffer, ref


def assert_matches(buffer, ref):
    assert int(buffer.size) == ref.size
    assert int(buffer.episode_count) == ref.episode_count
    for slot in range(ref.size):
        assert as_tuple(index(buffer.levels, slot)) == ref.levels[slot], f"level in slot {slot}"
    np.testing.assert_allclose(buffer.scores, ref.scores, atol=1e-6)
    np.testing.assert_allclose(buffer.max_returns, ref.max_returns, atol=1e-6)
    np.testing.assert_array_equal(buffer.timestamps, ref.timestamps)
    assert all(np.isfinite(np.asarray(leaf)).all() for leaf in jax.tree_util.tree_leaves(buffer))


def offer(buffer, ref, idents, scores, admit=None, temperature=0.3, coef=0.5,
          duplicate_check=False):
    """Offers the levels to both; checks the slots agree and returns them. Offers are padded to
    OFFER_LENGTH with levels not admitted, so that ``insert`` compiles once per duplicate check."""
    n = len(idents)
    admit = [True] * n if admit is None else admit
    pad = OFFER_LENGTH - n
    idents, scores = list(idents) + [0] * pad, list(scores) + [0.0] * pad
    admit = admit + [False] * pad
    max_returns = [0.5 + 0.125 * i for i in range(OFFER_LENGTH)]
    buffer, slots = insert(buffer, batch(idents), jnp.array(scores, jnp.float32),
                           jnp.array(max_returns, jnp.float32), jnp.array(admit), temperature,
                           coef, duplicate_check=duplicate_check)
    expected = [ref.insert(as_tuple(make_level(i)), s, m, temperature, coef, duplicate_check)
                if a else -1 for i, s, m, a in zip(idents, scores, max_returns, admit)]
    np.testing.assert_array_equal(slots, expected)
    return buffer, np.asarray(slots)[:n]


# -- insertion ----------------------------------------------------------------------------------


def test_empty_buffer_is_finite_and_weightless():
    buffer = lb.empty(make_level(0), CAPACITY)
    assert_matches(buffer, Reference(CAPACITY))
    assert float(lb.fill_ratio(buffer)) == 0.0
    np.testing.assert_array_equal(lb.weights(buffer, 0.3, 0.5), np.zeros(CAPACITY))
    buffer, slots = sample(jax.random.PRNGKey(0), buffer, n=DRAWS, temperature=0.3,
                           staleness_coef=0.5)
    assert all(np.isfinite(np.asarray(leaf)).all() for leaf in jax.tree_util.tree_leaves(buffer))
    assert ((np.asarray(slots) >= 0) & (np.asarray(slots) < CAPACITY)).all()


def test_insert_while_not_full_fills_the_next_slots():
    buffer, ref = lb.empty(make_level(0), CAPACITY), Reference(CAPACITY)
    buffer, slots = offer(buffer, ref, [1, 2, 3], [0.5, 0.25, 1.0])
    np.testing.assert_array_equal(slots, [0, 1, 2])
    assert_matches(buffer, ref)
    np.testing.assert_array_equal(buffer.timestamps[:3], [1, 2, 3])
    assert float(lb.fill_ratio(buffer)) == pytest.approx(0.5)
    # While not full every level goes in, however low its score.
    buffer, slots = offer(buffer, ref, [4, 5, 6, 7], [-2.0, 0.0, 0.125, 4.0])
    assert_matches(buffer, ref)
    assert ref.size == CAPACITY and float(lb.fill_ratio(buffer)) == 1.0


def test_full_buffer_evicts_the_lowest_weight_only_for_a_higher_score():
    # Slot 5 has the lowest score but is very stale; slot 1 is the lowest in weight.
    buffer, ref = hand_built([1, 2, 3, 4, 5, 6], [2.0, 0.5, 1.5, 1.0, 3.0, 0.25],
                             [20, 20, 18, 19, 17, 1], episode_count=20)
    w = ref.weights(0.3, 0.5)
    lowest = w.index(min(w))
    assert lowest == 1 and ref.scores.index(min(ref.scores)) == 5
    # Equal to the target's score, lower, then higher: only the last goes in.
    buffer, slots = offer(buffer, ref, [10, 11], [0.5, 0.375])
    np.testing.assert_array_equal(slots, [-1, -1])
    assert ref.episode_count == 22                 # refused levels still count as episodes
    assert_matches(buffer, ref)
    buffer, slots = offer(buffer, ref, [12], [0.75])
    assert slots[0] == lowest
    assert_matches(buffer, ref)
    assert int(buffer.timestamps[lowest]) == 23 and int(buffer.size) == CAPACITY
    # A longer sequence, the target moving as scores and staleness change.
    buffer, _ = offer(buffer, ref, [13, 14, 15, 16, 17], [5.0, 0.0, 2.5, 1.25, 6.0])
    assert_matches(buffer, ref)


def test_not_admitted_levels_change_nothing():
    buffer, ref = hand_built([1, 2, 3], [1.0, 2.0, 3.0], [1, 2, 3], episode_count=3)
    after, slots = offer(buffer, ref, [4, 5], [9.0, 9.0], admit=[False, False])
    np.testing.assert_array_equal(slots, [-1, -1])
    jax.tree_util.tree_map(np.testing.assert_array_equal, after, buffer)
    after, slots = offer(buffer, ref, [4, 5, 6], [9.0, 9.0, 9.0], admit=[True, False, True])
    np.testing.assert_array_equal(slots, [3, -1, 4])
    assert_matches(after, ref)


def test_duplicate_is_rescored_in_place():
    buffer, ref = hand_built([1, 2, 3], [1.0, 2.0, 3.0], [1, 2, 3], episode_count=3)
    checked, slots = offer(buffer, ref, [2], [0.25], duplicate_check=True)
    assert slots[0] == 1 and int(checked.size) == 3
    assert float(checked.scores[1]) == 0.25          # replaced, even by a lower score
    assert int(checked.timestamps[1]) == 4 and int(checked.episode_count) == 4
    assert_matches(checked, ref)
    # Twice in one batch: the second copy finds the first.
    checked, slots = offer(checked, ref, [7, 7], [1.5, 0.5], duplicate_check=True)
    np.testing.assert_array_equal(slots, [3, 3])
    assert_matches(checked, ref)


def test_without_duplicate_check_an_equal_level_takes_a_new_slot():
    buffer, ref = hand_built([1, 2, 3], [1.0, 2.0, 3.0], [1, 2, 3], episode_count=3)
    unchecked, slots = offer(buffer, ref, [2], [0.25], duplicate_check=False)
    assert slots[0] == 3 and int(unchecked.size) == 4
    assert_matches(unchecked, ref)


def test_duplicate_check_ignores_unfilled_slots():
    # The unfilled slots hold the example level; offering it again must fill slot 0.
    buffer, ref = lb.empty(make_level(0), CAPACITY), Reference(CAPACITY)
    buffer, slots = offer(buffer, ref, [0, 0], [1.0, 2.0], duplicate_check=True)
    np.testing.assert_array_equal(slots, [0, 0])
    assert int(buffer.size) == 1
    assert_matches(buffer, ref)


def test_find():
    buffer, _ = hand_built([4, 5, 6], [1.0, 2.0, 3.0], [1, 2, 3], episode_count=3)
    assert int(lb.find(buffer, make_level(6))) == 2
    assert int(lb.find(buffer, make_level(7))) == -1
    assert int(lb.find(buffer, make_level(0))) == -1    # stored only in unfilled slots
    # Levels differing only in the start direction are different levels.
    turned = make_level(5).replace(agent_dir=jnp.int32(3))
    assert int(lb.find(buffer, turned)) == -1


# -- weights ------------------------------------------------------------------------------------


def test_rank_weights_by_hand():
    buffer, _ = hand_built([1, 2, 3], [3.0, 1.0, 2.0], [0, 0, 0], episode_count=0)
    # Ranks 1, 3, 2: weights 1, 1/3, 1/2 over their sum 11/6.
    np.testing.assert_allclose(lb.score_weights(buffer, 1.0),
                               [6 / 11, 2 / 11, 3 / 11, 0, 0, 0], atol=1e-6)
    # Every staleness 0: uniform over the filled slots.
    np.testing.assert_allclose(lb.staleness_weights(buffer), [1 / 3] * 3 + [0] * 3, atol=1e-6)


@pytest.mark.parametrize("temperature, coef", [(1.0, 0.5), (0.3, 0.1), (2.0, 0.9), (0.1, 0.0)])
def test_weights_equal_the_reference(temperature, coef):
    # Partially filled, with ties in score (and in staleness).
    buffer, ref = hand_built([1, 2, 3, 4, 5], [0.5, 2.0, 0.5, 2.0, -1.0], [3, 9, 1, 9, 5],
                             episode_count=12)
    np.testing.assert_allclose(lb.score_weights(buffer, temperature),
                               ref.score_weights(temperature), atol=1e-6)
    np.testing.assert_allclose(lb.staleness_weights(buffer), ref.staleness_weights(), atol=1e-6)
    np.testing.assert_allclose(lb.weights(buffer, temperature, coef),
                               ref.weights(temperature, coef), atol=1e-6)
    assert float(lb.weights(buffer, temperature, coef)[5]) == 0.0
    # Ties go in slot order: slot 1 ranks above slot 3, slot 0 above slot 2.
    score_w = np.asarray(lb.score_weights(buffer, temperature))
    assert score_w[1] > score_w[3] > score_w[0] > score_w[2] > score_w[4]


# -- sampling -----------------------------------------------------------------------------------


def test_sampling_stamps_timestamps_like_the_reference():
    buffer, ref = hand_built([1, 2, 3, 4, 5], [0.5, 2.0, 1.0, 3.0, 0.25], [3, 9, 1, 7, 5],
                             episode_count=10)
    for seed in range(3):
        buffer, slots = sample(jax.random.PRNGKey(seed), buffer, n=DRAWS, temperature=0.5,
                               staleness_coef=0.3)
        for slot in np.asarray(slots):
            assert 0 <= slot < ref.size
            ref.draw(int(slot))
        assert_matches(buffer, ref)
        assert float(lb.staleness_weights(buffer)[int(slots[-1])]) == 0.0


def test_draws_of_one_batch_see_each_others_stamps():
    # Staleness alone, all equally fresh: the first draw is uniform and then not stale at all,
    # so the second draw of the batch can never repeat it.
    buffer, ref = hand_built([1, 2, 3, 4], [1.0, 2.0, 3.0, 4.0], [5, 5, 5, 5], episode_count=5)
    keys = jax.random.split(jax.random.PRNGKey(1), 2000)
    after, slots = jax.jit(jax.vmap(
        lambda key: lb.sample(key, buffer, 4, 1.0, 1.0)))(keys)
    slots = np.asarray(slots)
    assert (slots[:, 1] != slots[:, 0]).all()
    assert set(np.unique(slots)) == {0, 1, 2, 3}
    for draw in range(20):
        replay = Reference(CAPACITY)
        replay.timestamps, replay.episode_count = list(ref.timestamps), ref.episode_count
        for slot in slots[draw]:
            replay.draw(int(slot))
        np.testing.assert_array_equal(after.timestamps[draw], replay.timestamps)
        assert int(after.episode_count[draw]) == replay.episode_count


def test_draw_frequencies_follow_the_weights():
    temperature, coef, tolerance, draws = 0.5, 0.3, 0.015, 20_000
    buffer, ref = hand_built([1, 2, 3, 4, 5], [0.5, 2.0, 1.0, 2.0, 0.25], [3, 9, 1, 7, 5],
                             episode_count=10)
    keys = jax.random.split(jax.random.PRNGKey(2), draws)
    slots = jax.jit(jax.vmap(
        lambda key: lb.sample(key, buffer, 1, temperature, coef)[1][0]))(keys)
    frequencies = np.bincount(np.asarray(slots), minlength=CAPACITY) / draws
    expected = np.array(ref.weights(temperature, coef))
    np.testing.assert_allclose(frequencies, expected, atol=tolerance)
    assert frequencies[5] == 0.0
    # The tolerance is tight enough to tell the formula from its likely mistakes.
    wrong = {"temperature ignored": ref.weights(1.0, coef),
             "staleness ignored": ref.weights(temperature, 0.0),
             "scores ignored": ref.weights(temperature, 1.0)}
    for name, weights in wrong.items():
        assert np.abs(np.array(weights) - expected).max() > 3 * tolerance, name


# -- rescoring ----------------------------------------------------------------------------------


def test_update_keeps_the_last_write_and_skips_the_rest():
    buffer, ref = hand_built([1, 2, 3, 4], [1.0, 2.0, 3.0, 4.0], [1, 2, 3, 4], episode_count=4)
    slots = [2, 0, 2, 1, -1, 5]
    scores = [7.0, 8.0, 9.0, 10.0, 11.0, 12.0]
    max_returns = [0.25, 0.5, 0.75, 1.0, 1.25, 1.5]
    admit = [True, True, True, False, True, True]
    after = update(buffer, jnp.array(slots), jnp.array(scores), jnp.array(max_returns),
                   jnp.array(admit))
    # Slot 1 is not admitted; -1 and the unfilled slot 5 are not filled slots.
    for slot, score, max_return, admitted in zip(slots, scores, max_returns, admit):
        if admitted and 0 <= slot < ref.size:
            ref.update(slot, score, max_return)
    assert_matches(after, ref)
    assert float(after.scores[2]) == 9.0 and float(after.max_returns[2]) == 0.75


# -- jit and vmap -------------------------------------------------------------------------------


def test_vmap_over_buffers_equals_separate_calls():
    # One buffer full (eviction by weight), one not: under vmap both branches run together.
    full, _ = hand_built([1, 2, 3, 4, 5, 6], [2.0, 0.5, 1.5, 1.0, 3.0, 0.25],
                         [20, 20, 18, 19, 17, 1], episode_count=20)
    half_full, _ = hand_built([7, 8], [1.0, 0.5], [1, 2], episode_count=2)
    offered = [batch([9, 2, 10]), batch([11, 8, 8])]
    scores = jnp.array([[0.75, 4.0, 0.125], [2.0, 3.0, 0.25]])
    max_returns = jnp.array([[0.5, 0.25, 0.75], [0.125, 1.0, 0.5]])
    admit = jnp.array([[True, True, True], [True, False, True]])
    keys = jax.random.split(jax.random.PRNGKey(3), 2)

    def step(key, buffer, levels, scores, max_returns, admit):
        buffer, inserted = lb.insert(buffer, levels, scores, max_returns, admit, 0.3, 0.5,
                                     duplicate_check=True)
        buffer, drawn = lb.sample(key, buffer, 4, 0.3, 0.5)
        buffer = lb.update(buffer, drawn, scores[0] + jnp.arange(4.0),
                           max_returns[0] * jnp.arange(4.0), jnp.ones(4, bool))
        return buffer, inserted, drawn, lb.weights(buffer, 0.3, 0.5)

    stacked = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), full, half_full)
    batched = jax.jit(jax.vmap(step))(keys, stacked, stack(offered), scores, max_returns, admit)
    single = jax.jit(step)
    for b, buffer in enumerate([full, half_full]):
        separate = single(keys[b], buffer, offered[b], scores[b], max_returns[b], admit[b])
        mine = jax.tree_util.tree_map(operator.itemgetter(b), batched)
        jax.tree_util.tree_map(partial(np.testing.assert_allclose, atol=1e-6), mine, separate)
