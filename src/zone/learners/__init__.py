"""The students' learning rules, what they fit beside the policy, and the rollouts they learn
from: ``ppo`` (with GAE), ``trpo`` with its ``baselines`` and ``mlp_baseline``, ``sac`` with its
``replay`` buffers, and ``rollout`` (episodes of any policy in any world, shared by every
learner and teacher).

A learner is an object with ``init(key, params) -> state``, ``params(state)`` and
``update(key, state, trajectory, end, mask=None) -> (state, metrics)``, where ``trajectory`` and
``end`` are what ``rollout.collect`` returns and ``mask`` (T, B), where given, weights the steps
that count. ``ppo.PPOLearner`` and ``trpo.TRPOLearner`` are the two.
"""
