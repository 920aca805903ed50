"""The generated MLP: shapes, flat layout, and agreement of the torch and float64 references."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tenet.errors import TenetError
from tenet.hypernet import HyperConfig, TeNet
from tenet.policy import PolicySpec, TorchPolicy, batched_forward, reference_act, unflatten


def test_metaworld_spec_has_the_documented_parameter_count():
    spec = PolicySpec(obs_dim=39, act_dim=4)
    assert spec.layer_shapes() == [(256, 39), (128, 256), (4, 128)]
    assert spec.param_count == 39 * 256 + 256 + 256 * 128 + 128 + 128 * 4 + 4 == 43652


def test_flat_layout_is_weight_row_major_then_bias():
    spec = PolicySpec(obs_dim=3, act_dim=2, hidden=(4,))
    flat = np.arange(spec.param_count, dtype=np.float32)
    (w0, b0), (w1, b1) = unflatten(spec, flat)
    assert w0.shape == (4, 3) and w0[1, 0] == 3 and b0[0] == 12
    assert w1.shape == (2, 4) and w1[0, 0] == 16 and b1[-1] == spec.param_count - 1
    with pytest.raises(TenetError):
        unflatten(spec, flat[:-1])


def test_torch_policy_matches_float64_reference_and_clips():
    rng = np.random.default_rng(0)
    spec = PolicySpec(obs_dim=39, act_dim=4)
    flat = rng.normal(0, 0.2, spec.param_count).astype(np.float32)
    mean, std = rng.normal(size=39).astype(np.float32), rng.uniform(0.5, 2, 39).astype(np.float32)
    policy = TorchPolicy(spec, flat, mean, std)
    obs = rng.normal(size=(64, 39)).astype(np.float32)
    ours = policy(torch.from_numpy(obs)).numpy()
    ref = reference_act(spec, flat, mean, std, obs)
    assert np.max(np.abs(ours - ref)) < 1e-5
    assert ours.min() >= -1 and ours.max() <= 1 and (np.abs(ours) == 1).any()  # big weights: clipping happens


def test_non_finite_observations_act_as_the_training_mean():
    rng = np.random.default_rng(1)
    spec = PolicySpec(obs_dim=5, act_dim=2, hidden=(8,))
    flat = rng.normal(size=spec.param_count).astype(np.float32)
    mean, std = rng.normal(size=5).astype(np.float32), np.ones(5, np.float32)
    policy = TorchPolicy(spec, flat, mean, std)
    obs = rng.normal(size=5).astype(np.float32)
    bad = obs.copy()
    bad[[1, 3]] = [np.nan, np.inf]
    fixed = obs.copy()
    fixed[[1, 3]] = mean[[1, 3]]
    assert np.array_equal(policy.act(bad), policy.act(fixed))
    assert np.all(np.isfinite(reference_act(spec, flat, mean, std, bad)))


def test_batched_forward_equals_one_policy_at_a_time():
    torch.manual_seed(0)
    spec = PolicySpec(obs_dim=39, act_dim=4)
    model = TeNet(spec, HyperConfig(embed_dim=16, cond_dim=8))
    theta, _ = model(torch.randn(3, 16))
    x = torch.randn(3, 5, 39)
    out = batched_forward(spec, theta, x)
    for t in range(3):
        h = x[t].double().numpy()
        layers = unflatten(spec, theta[t].detach().double().numpy())
        for k, (w, b) in enumerate(layers):
            h = h @ w.T + b
            h = np.maximum(h, 0) if k < len(layers) - 1 else h
        assert np.allclose(out[t].detach().numpy(), h, atol=1e-5)


def test_hypernetwork_starts_near_its_base_and_differs_per_sentence():
    torch.manual_seed(0)
    spec = PolicySpec(obs_dim=39, act_dim=4)
    model = TeNet(spec, HyperConfig(embed_dim=32, cond_dim=16, offset_scale=0.1))
    theta, log_std = model(torch.nn.functional.normalize(torch.randn(2, 32), dim=-1))
    offset = (theta - model.base).detach()
    assert offset.std() < 0.2 * model.base.detach().std()  # small generated offset at init
    assert not torch.allclose(theta[0], theta[1])
    assert log_std.shape == (2, 4)
