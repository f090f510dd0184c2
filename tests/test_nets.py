"""The networks: the patch convolution equals flax's convolution, and the sizes are PAIRED's."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from zone.nets import PatchConv, StudentConfig, TeacherNetConfig, count_params, make_student, make_teacher_net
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
    key = jax.random.PRNGKey(0)
    student = make_student(StudentConfig())
    obs = Observation(image=jnp.zeros((1, 1, 5, 5, 3), jnp.uint8), agent_dir=jnp.zeros((1, 1), jnp.int32))
    assert count_params(student.init(key, obs, jnp.ones((1, 1), bool))) == 432_929

    teacher = make_teacher_net(TeacherNetConfig(), num_cells=169, num_steps=52)
    editor_obs = EditorObservation(image=jnp.zeros((1, 1, 15, 15, 3), jnp.uint8),
                                   time=jnp.zeros((1, 1), jnp.int32), noise=jnp.zeros((1, 1, 50)))
    params = teacher.init(key, editor_obs, jnp.ones((1, 1), bool))
    # conv 3*3*3*128 + 128; step one-hot 53 -> 10; LSTM input (13*13*128 + 10 + 50) -> 1024 and
    # 256 -> 1024 recurrent; heads 256 -> 32 -> 169 and 256 -> 32 -> 1.
    lstm_inputs = 13 * 13 * 128 + 10 + 50
    expected = ((27 * 128 + 128) + (53 * 10 + 10) + (lstm_inputs * 1024 + 1024) + 256 * 1024
                + (256 * 32 + 32) + (32 * 169 + 169) + (256 * 32 + 32) + (32 + 1))
    assert count_params(params) == expected
    logits, values, carry = teacher.apply(params, editor_obs, jnp.ones((1, 1), bool))
    assert logits.shape == (1, 1, 169) and values.shape == (1, 1) and carry.h.shape == (1, 256)
