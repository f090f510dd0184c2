"""The networks: the patch convolution equals flax's convolution, and the sizes are PAIRED's."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zone.nets.maze import (PatchConv, StudentConfig, TeacherNetConfig, count_params, make_student,
                       make_teacher_net, orthogonal)
from zone.envs.maze.editor import EditorObservation
from zone.envs.maze.env import Observation


def test_patch_conv_equals_flax_conv_outputs_and_weight_gradients():
    key = jax.random.PRNGKey(0)
    images = jax.random.randint(key, (6, 7, 5, 3), 0, 11).astype(jnp.float32)
    ours, reference = PatchConv(8, (3, 3)), nn.Conv(8, (3, 3), padding="VALID")
    params = ours.init(key, images)
    assert jax.tree_util.tree_map(jnp.shape, params) == jax.tree_util.tree_map(
        jnp.shape, reference.init(key, images))
    np.testing.assert_allclose(ours.apply(params, images), reference.apply(params, images),
                               rtol=1e-5, atol=1e-5)
    target = jax.random.normal(key, (6, 5, 3, 8))
    loss = lambda net: lambda p: ((net.apply(p, images) - target) ** 2).sum()
    ours_grad, reference_grad = jax.grad(loss(ours))(params), jax.grad(loss(reference))(params)
    for a, b in zip(jax.tree_util.tree_leaves(ours_grad), jax.tree_util.tree_leaves(reference_grad)):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-4)


def test_network_sizes_are_paireds():
    # Shapes only (jax.eval_shape): the sizes do not need the orthogonal initialisation of the
    # teacher's 21,692 x 1,024 input kernel, a QR that took most of two minutes on a busy machine.
    key = jax.random.PRNGKey(0)
    student = make_student(StudentConfig())
    obs = Observation(image=jnp.zeros((1, 1, 5, 5, 3), jnp.uint8), agent_dir=jnp.zeros((1, 1), jnp.int32))
    assert count_params(jax.eval_shape(student.init, key, obs, jnp.ones((1, 1), bool))) == 432_929

    teacher = make_teacher_net(TeacherNetConfig(), num_cells=169, num_steps=52)
    editor_obs = EditorObservation(image=jnp.zeros((1, 1, 15, 15, 3), jnp.uint8),
                                   time=jnp.zeros((1, 1), jnp.int32), noise=jnp.zeros((1, 1, 50)))
    params = jax.eval_shape(teacher.init, key, editor_obs, jnp.ones((1, 1), bool))
    # conv 3*3*3*128 + 128; step one-hot 53 -> 10; LSTM input (13*13*128 + 10 + 50) -> 1024 and
    # 256 -> 1024 recurrent; heads 256 -> 32 -> 169 and 256 -> 32 -> 1.
    lstm_inputs = 13 * 13 * 128 + 10 + 50
    expected = ((27 * 128 + 128) + (53 * 10 + 10) + (lstm_inputs * 1024 + 1024) + 256 * 1024
                + (256 * 32 + 32) + (32 * 169 + 169) + (256 * 32 + 32) + (32 + 1))
    assert count_params(params) == expected
    policy, values, carry = jax.eval_shape(teacher.apply, params, editor_obs, jnp.ones((1, 1), bool))
    assert policy.logits.shape == (1, 1, 169) and values.shape == (1, 1) and carry.h.shape == (1, 256)


# -- what the networks see and how they start: ucl-dark/paired's choices --------------------

SMALL_TEACHER = TeacherNetConfig(conv_filters=8, lstm_size=32)


def _student_and_params(key=jax.random.PRNGKey(1)):
    student = make_student(StudentConfig())
    obs = Observation(image=jnp.zeros((1, 1, 5, 5, 3), jnp.uint8), agent_dir=jnp.zeros((1, 1), jnp.int32))
    return student, student.init(key, obs, jnp.ones((1, 1), bool))["params"]


def _teacher_and_params(key=jax.random.PRNGKey(2)):
    teacher = make_teacher_net(SMALL_TEACHER, num_cells=169, num_steps=52)
    obs = EditorObservation(image=jnp.zeros((1, 1, 15, 15, 3), jnp.uint8),
                            time=jnp.zeros((1, 1), jnp.int32), noise=jnp.zeros((1, 1, 50)))
    return teacher, teacher.init(key, obs, jnp.ones((1, 1), bool))["params"]


# (layer, gain) of every orthogonally initialised kernel in the shared core.
ORTHOGONAL_GAINS = {"lstm_in": 1.0, "actor_hidden": 2 ** 0.5, "critic_hidden": 2 ** 0.5,
                    "actor_out": 0.01, "critic_out": 1.0}


@pytest.mark.parametrize("shape", [(12, 5), (5, 12)])
def test_vmapped_orthogonal_kernels_are_each_kernel_drawn_alone(shape):
    # Under vmap the host QR takes the whole stack at once; each kernel must be the one its key
    # draws alone, with orthonormal columns (or rows) times the gain.
    init = orthogonal(gain=2.0)
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    stacked = np.asarray(jax.vmap(lambda k: init(k, shape))(keys))
    for key, kernel in zip(keys, stacked):
        np.testing.assert_array_equal(kernel, np.asarray(init(key, shape)))
        np.testing.assert_allclose(np.linalg.svd(kernel, compute_uv=False), 2.0, rtol=1e-5)
    assert not np.array_equal(stacked[0], stacked[1])


@pytest.mark.parametrize("which", ["student", "teacher"])
def test_initialisers_are_the_references_layer_by_layer(which):
    net, params = _student_and_params() if which == "student" else _teacher_and_params()
    core = params["core"]
    for name, gain in ORTHOGONAL_GAINS.items():
        singular = np.linalg.svd(np.asarray(core[name]["kernel"]), compute_uv=False)
        np.testing.assert_allclose(singular, gain, rtol=1e-4, err_msg=name)
        assert not np.any(np.asarray(core[name]["bias"])), name
    np.testing.assert_allclose(np.linalg.svd(np.asarray(core["lstm_hh"]), compute_uv=False),
                               1.0, rtol=1e-4)

    # Convolution: Glorot-uniform (bound sqrt(6 / (fan_in + fan_out)), std bound / sqrt(3)),
    # zero bias.
    kernel = np.asarray(params["conv"]["kernel"])
    kh, kw, c_in, c_out = kernel.shape
    bound = np.sqrt(6.0 / (kh * kw * (c_in + c_out)))
    assert np.abs(kernel).max() <= bound
    assert kernel.std() == pytest.approx(bound / np.sqrt(3.0), rel=0.15)
    assert not np.any(np.asarray(params["conv"]["bias"]))

    # Embedding of the direction / step one-hot: PyTorch's default, weights and bias uniform in
    # +-1/sqrt(fan_in), the bias not zero.
    embedding = params["direction" if which == "student" else "time"]
    fan_in = embedding["kernel"].shape[0]
    for part in ("kernel", "bias"):
        values = np.asarray(embedding[part])
        assert np.abs(values).max() <= fan_in ** -0.5
        assert np.abs(values).max() > 0.5 * fan_in ** -0.5


@pytest.mark.parametrize("which", ["student", "teacher"])
def test_starting_policy_is_near_uniform(which):
    key = jax.random.PRNGKey(3)
    if which == "student":
        net, params = _student_and_params()
        obs = Observation(image=jax.random.randint(key, (4, 8, 5, 5, 3), 0, 11).astype(jnp.uint8),
                          agent_dir=jax.random.randint(key, (4, 8), 0, 4))
    else:
        net, params = _teacher_and_params()
        obs = EditorObservation(image=jax.random.randint(key, (4, 8, 15, 15, 3), 0, 11).astype(jnp.uint8),
                                time=jax.random.randint(key, (4, 8), 0, 53),
                                noise=jax.random.uniform(key, (4, 8, 50)))
    policy, _, _ = net.apply({"params": params}, obs, jnp.zeros((4, 8), bool).at[0].set(True))
    probs = np.asarray(policy.probs)
    n = probs.shape[-1]
    # Policy gain 0.01 on 32 tanh units: every logit within about 0.06 of the others.
    assert np.abs(probs * n - 1).max() < 0.1
    entropy = -(probs * np.log(probs)).sum(-1)
    assert entropy.min() > np.log(n) - 1e-3


def test_networks_see_the_encoding_divided_by_ten():
    student, params = _student_and_params()
    image = jax.random.randint(jax.random.PRNGKey(4), (1, 3, 5, 5, 3), 0, 11).astype(jnp.uint8)
    obs = Observation(image=image, agent_dir=jnp.zeros((1, 3), jnp.int32))
    _, state = student.apply({"params": params}, obs, jnp.ones((1, 3), bool),
                             capture_intermediates=True, mutable=["intermediates"])
    conv_out = state["intermediates"]["conv"]["__call__"][0]
    expected = PatchConv(16).apply({"params": params["conv"]},
                                   image[0].astype(jnp.float32) / 10.0)
    np.testing.assert_allclose(conv_out, expected, rtol=1e-5, atol=1e-6)
