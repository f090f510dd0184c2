"""The students' learning rules and what they fit beside the policy (TRPO, its baselines).

A learner is an object with ``init(key, params) -> state``, ``params(state)`` and
``update(key, state, trajectory, end, mask=None) -> (state, metrics)``, where ``trajectory`` and
``end`` are what ``zone.rollout.collect`` returns and ``mask`` (T, B), where given, weights the
steps that count. ``zone.ppo.PPOLearner`` and ``zone.learners.trpo.TRPOLearner`` are the two.
"""
