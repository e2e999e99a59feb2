"""Architecture of the learned observers against the paper (inspecting the modules), and the
compiled kernels (:mod:`sideslip.kernels`, fed by the one network description) against the
torch modules, the reference (two formulations of one network)."""

import math

import numpy as np
import pytest
import torch
from torch import nn

from sideslip.kernels import PackedChain, dense_chain_forward, tanh
from sideslip.observers.learned.kernels import PackedGRU, pack
from sideslip.observers.learned.networks import (
    HybridGRU,
    HybridMLP,
    gru_spec,
    load_mlp_spec,
    mlp_spec,
)


def _layers(seq: nn.Sequential) -> list[nn.Module]:
    return list(seq.children())


def _assert_dense_tanh(seq: nn.Sequential, sizes: list[tuple[int, int]]) -> None:
    mods = _layers(seq)
    assert len(mods) == 2 * len(sizes)
    for i, (n_in, n_out) in enumerate(sizes):
        lin, act = mods[2 * i], mods[2 * i + 1]
        assert isinstance(lin, nn.Linear) and isinstance(act, nn.Tanh)
        assert (lin.in_features, lin.out_features) == (n_in, n_out)


def test_hybrid_mlp_is_the_papers_architecture():
    m = HybridMLP(8)
    # stage 1: 16, 32, 64, 128 with tanh, fed with the 8 measurements only
    _assert_dense_tanh(m.stage1, [(8, 16), (16, 32), (32, 64), (64, 128)])
    # stage 2: the 128 outputs + beta_kin -> 32, 16 with tanh
    _assert_dense_tanh(m.stage2, [(129, 32), (32, 16)])
    # linear output: a Linear(16, 1) with no activation after it
    assert isinstance(m.output, nn.Linear)
    assert (m.output.in_features, m.output.out_features) == (16, 1)
    assert [type(c) for c in m.children()] == [nn.Sequential, nn.Sequential, nn.Linear]


def test_stage1_ablation_moves_beta_kin_to_the_input():
    m = HybridMLP(8, kin_stage=1)
    _assert_dense_tanh(m.stage1, [(9, 16), (16, 32), (32, 64), (64, 128)])
    _assert_dense_tanh(m.stage2, [(128, 32), (32, 16)])


@pytest.mark.parametrize("kin_stage, stage1_sees_beta_kin", [(2, False), (1, True)])
def test_where_beta_kin_joins(kin_stage, stage1_sees_beta_kin):
    """Changing β_kin changes stage 1's output only when β_kin is fed into stage 1."""
    torch.manual_seed(0)
    m = HybridMLP(8, kin_stage=kin_stage)
    seen: list[torch.Tensor] = []
    m.stage1.register_forward_hook(lambda mod, inp, out: seen.append(out.detach().clone()))
    x = torch.randn(5, 8)
    y1 = m(x, torch.zeros(5, 1))
    y2 = m(x, torch.ones(5, 1))
    assert not torch.equal(y1, y2)  # β_kin always reaches the output
    assert torch.equal(seen[0], seen[1]) is not stage1_sees_beta_kin


def test_xavier_uniform_init_and_zero_biases():
    torch.manual_seed(1)
    m = HybridMLP(8)
    for lin in m.linear_layers():
        fan_out, fan_in = lin.weight.shape
        bound = math.sqrt(6.0 / (fan_in + fan_out))
        w = lin.weight.detach().numpy()
        assert np.all(np.abs(w) <= bound + 1e-7)
        assert torch.count_nonzero(lin.bias) == 0
        if w.size >= 1000:  # uniform(-a, a) has std a/√3
            assert w.std() == pytest.approx(bound / math.sqrt(3), rel=0.08)


def test_hybrid_gru_structure():
    m = HybridGRU(9, hidden=64, projection=64, head=(32,))
    proj = _layers(m.projection)
    assert isinstance(proj[0], nn.Linear) and isinstance(proj[1], nn.Tanh)
    assert (proj[0].in_features, proj[0].out_features) == (9, 64)
    assert isinstance(m.gru, nn.GRU)
    assert (m.gru.input_size, m.gru.hidden_size, m.gru.num_layers) == (64, 64, 1)
    assert m.gru.batch_first
    _assert_dense_tanh(m.head, [(64, 32)])
    assert (m.output.in_features, m.output.out_features) == (32, 1)


def test_the_description_is_the_modules_layers():
    torch.manual_seed(4)
    m = HybridMLP(8)
    chain = mlp_spec(m)
    assert [(layer.n_in, layer.n_out, layer.tanh) for layer in chain.layers] == [
        (8, 16, True), (16, 32, True), (32, 64, True), (64, 128, True), (129, 32, True),
        (32, 16, True), (16, 1, False)]
    assert chain.inject_at == m.inject_layer == 4
    for lin, layer in zip(m.linear_layers(), chain.layers, strict=True):
        np.testing.assert_array_equal(layer.weight, lin.weight.detach().numpy().T)
    # and back: new weights written into the module are what it computes with
    other = HybridMLP(8)
    load_mlp_spec(other, chain)
    for a, b in zip(m.state_dict().values(), other.state_dict().values(), strict=True):
        np.testing.assert_array_equal(a.numpy(), b.numpy())


def test_tanh_forms():
    x = np.linspace(-12.0, 12.0, 4001)
    f64 = np.array([tanh(v) for v in x])
    assert np.max(np.abs(f64 - np.tanh(x))) < 3e-16
    x32 = x.astype(np.float32)
    f32 = np.array([tanh(v) for v in x32])
    assert np.max(np.abs(f32 - np.tanh(x32.astype(np.float64)))) < 3e-7
    assert tanh(0.0) == 0.0 and tanh(-1.5) == -tanh(1.5)


@pytest.mark.parametrize("kin_stage", [1, 2])
def test_compiled_mlp_forward_equals_module(kin_stage):
    torch.manual_seed(2)
    m = HybridMLP(8, kin_stage=kin_stage).double()
    x = torch.randn(50, 8, dtype=torch.float64)
    k = torch.randn(50, 1, dtype=torch.float64)
    ref = m(x, k).detach().numpy()
    chain = pack(mlp_spec(m))
    out = chain.forward(x.numpy(), k.numpy())
    np.testing.assert_allclose(out[:, 0], ref, rtol=0, atol=1e-13)
    # one row at a time (the streaming step) through the same kernel
    row = np.array([dense_chain_forward(chain.theta, chain.layout, chain.inject,
                                        x.numpy()[i:i + 1], k.numpy()[i])[0][0, 0]
                    for i in range(50)])
    np.testing.assert_allclose(row, ref, rtol=0, atol=1e-13)


def test_compiled_float32_forward_equals_module():
    """The training precision: float32 weights and the float32 tanh."""
    torch.manual_seed(5)
    m = HybridMLP(8)
    x, k = torch.randn(300, 8), torch.randn(300, 1)
    ref = m(x, k).detach().numpy()
    spec = mlp_spec(m)
    chain = PackedChain.of([(la.weight, la.bias, la.tanh) for la in spec.layers],
                           spec.inject_at, dtype=np.float32)
    out = chain.forward(x.numpy(), k.numpy())
    assert out.dtype == np.float32
    np.testing.assert_allclose(out[:, 0], ref, rtol=0, atol=2e-6)


def test_compiled_gru_equals_torch_gru():
    torch.manual_seed(3)
    m = HybridGRU(9, hidden=16, projection=12, head=(8,)).double()
    # non-zero biases, so that every bias term of the GRU equations is exercised
    with torch.no_grad():
        for p in m.parameters():
            p.add_(0.1 * torch.randn_like(p))
    x = torch.randn(1, 80, 9, dtype=torch.float64)
    ref, h_ref = m(x)
    out, h = PackedGRU.of(gru_spec(m)).run(x[0].numpy())
    np.testing.assert_allclose(out, ref[0].detach().numpy(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(h, h_ref[0, 0].detach().numpy(), rtol=0, atol=1e-12)
