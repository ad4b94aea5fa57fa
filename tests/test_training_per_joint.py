"""The per-joint student: its dense export is the same function, and it shares what one
joint learns with the others."""

import numpy as np
import pytest
import torch

from drrl_core.training.per_joint import PerJointNet, to_numpy_policy
from drrl_core.training.residual import ResidualTrainCfg
from drrl_core.training.supervised import SupervisedCfg


def _random_net(seed=0, arch=(16, 8)):
    torch.manual_seed(seed)
    net = PerJointNet(18, 6, arch)
    for m in net.net:
        if isinstance(m, torch.nn.Linear):  # (the head starts at zero: give it weights)
            torch.nn.init.normal_(m.weight, std=0.5)
            torch.nn.init.normal_(m.bias, std=0.5)
    return net


def test_the_dense_export_is_the_shared_net_to_float_precision():
    net = _random_net()
    policy = to_numpy_policy(net)
    x = np.random.default_rng(1).normal(0, 0.5, (50, 18)).astype(np.float32)
    with torch.no_grad():
        want = torch.tanh(net(torch.as_tensor(x))).double().numpy()
    got = np.stack([policy(r) for r in x])
    assert np.abs(got - want).max() < 1e-5
    assert policy.obs_dim == 18 and policy.act_dim == 6


def test_joint_j_reads_its_own_step_and_every_joints_weight():
    policy = to_numpy_policy(_random_net(2))
    x = np.random.default_rng(3).normal(0, 0.5, 18)
    base = policy(x)

    def moved(idx):
        bumped = x.copy()
        bumped[idx] += 1.0
        return (np.abs(policy(bumped) - base) > 1e-9).tolist()

    assert moved([8, 14]) == [False, False, True, False, False, False]  # joint 3's step, d_hat
    assert moved([2]) == [True] * 6  # joint 3's w: the context every joint reads


def test_the_same_features_on_two_joints_differ_only_through_the_joint_input():
    net = _random_net(4)
    with torch.no_grad():
        for m in net.net:
            if isinstance(m, torch.nn.Linear):
                m.weight.mul_(0.2)  # (off tanh's saturation)
    x = np.tile(np.random.default_rng(5).normal(0, 0.5, (3, 1)), (1, 6)).reshape(18)
    a = to_numpy_policy(net)(x)
    assert np.ptp(a) > 1e-3  # which joint it is still changes the output
    with torch.no_grad():
        net.net[0].weight[:, 3:9] = 0.0  # the one-hot of the joint: no identity left
    a = to_numpy_policy(net)(x)
    assert np.ptp(a) < 1e-9


def test_the_memory_observation_adds_a_group_every_joint_reads():
    torch.manual_seed(7)
    net = PerJointNet(24, 6, (8,))
    for m in net.net:
        if isinstance(m, torch.nn.Linear):
            torch.nn.init.normal_(m.weight, std=0.1)
    policy = to_numpy_policy(net)
    x = np.random.default_rng(8).normal(0, 0.5, (20, 24)).astype(np.float32)
    with torch.no_grad():
        want = torch.tanh(net(torch.as_tensor(x))).double().numpy()
    assert np.abs(np.stack([policy(r) for r in x]) - want).max() < 1e-5
    bumped = x[0].copy()
    bumped[18 + 4] += 0.1  # joint 5's step memory: context for all
    assert np.all(np.abs(policy(bumped) - policy(x[0])) > 1e-9)


def test_a_fresh_student_is_the_zero_correction():
    policy = to_numpy_policy(PerJointNet(18, 6, (8,)))
    for x in np.random.default_rng(6).normal(0, 1, (5, 18)):
        assert policy(x).tolist() == [0.0] * 6


def test_bad_shapes_and_configs_are_refused():
    with pytest.raises(ValueError, match="feature groups"):
        PerJointNet(17, 6, (8,))
    with pytest.raises(ValueError, match="feature groups"):
        PerJointNet(30, 6, (8,))
    with pytest.raises(ValueError, match="hidden layer"):
        PerJointNet(18, 6, ())
    with pytest.raises(ValueError, match="SupervisedCfg.net"):
        SupervisedCfg(net="conv")
    with pytest.raises(ValueError, match="needs residual.observation in"):
        ResidualTrainCfg.from_preset(
            "cpu", student="room", supervised=SupervisedCfg(net="per-joint")
        )
