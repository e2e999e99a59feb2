"""The compiled GRU optimiser step (sideslip.training.gru_step) against PyTorch autograd: the
loss and every parameter's gradient of a batch, then several steps of clipped Adam, to float32
rounding; and the loop that runs it."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sideslip.errors import ConfigError
from sideslip.kernels.gru import gru_scan
from sideslip.observers.learned.networks import HybridGRU, gru_spec, load_gru_weights
from sideslip.training.config import TrainConfig
from sideslip.training.gru_step import CompiledGRU, gru_gradient
from sideslip.training.loop import thread_limit
from sideslip.training.sequences import SequenceData, _masked_mse, train_sequence

B, T, F = 6, 40, 7


def _batch(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((B, T, F)).astype(np.float32)
    y = np.tanh(x[..., 0] - 0.5 * x[..., 3]).astype(np.float32)
    m = (rng.random((B, T)) > 0.2).astype(np.float32)
    m[:, :5] = 0.0  # a burn-in
    return x, y, m


def _model(seed: int = 0) -> HybridGRU:
    torch.manual_seed(seed)
    return HybridGRU(F, hidden=16, projection=12, head=(10, 8))


#: The torch parameters in the order of the packed vector, and whether stored transposed.
_ORDER = [("projection.0.weight", True), ("projection.0.bias", False),
          ("gru.weight_ih_l0", True), ("gru.bias_ih_l0", False),
          ("gru.weight_hh_l0", True), ("gru.bias_hh_l0", False),
          ("head.0.weight", True), ("head.0.bias", False),
          ("head.2.weight", True), ("head.2.bias", False),
          ("output.weight", True), ("output.bias", False)]


def _packed(model: torch.nn.Module, which: str) -> np.ndarray:
    """The model's parameters (``"data"``) or gradients (``"grad"``) in the packed layout."""
    params = dict(model.named_parameters())
    parts = []
    for name, transposed in _ORDER:
        a = getattr(params[name], which).detach().numpy()
        parts.append((a.T if transposed else a).reshape(-1))
    return np.concatenate(parts)


def _time_major(*arrays: np.ndarray) -> list[np.ndarray]:
    return [np.ascontiguousarray(np.swapaxes(a, 0, 1)) for a in arrays]


def test_loss_and_gradient_equal_autograd() -> None:
    model = _model()
    x, y, m = _batch()
    step = CompiledGRU(gru_spec(model), TrainConfig(), lambda w: None)
    np.testing.assert_allclose(step.theta, _packed(model, "data"), rtol=1e-6, atol=1e-7)
    loss, w = gru_gradient(step.theta, step._grad, step._g_layout, step._h_off,
                           step._head_layout, *_time_major(x, y, m))
    ref = _masked_mse(model(torch.from_numpy(x))[0], torch.from_numpy(y), torch.from_numpy(m))
    ref.backward()
    assert w == m.sum()
    assert loss == pytest.approx(float(ref.detach()), rel=2e-6)
    want = _packed(model, "grad")
    # per parameter tensor: float32 rounding of sums of up to B·T terms
    off = 0
    for name, _ in _ORDER:
        n = dict(model.named_parameters())[name].numel()
        got, ref_g = step._grad[off:off + n], want[off:off + n]
        assert np.max(np.abs(got - ref_g)) <= 2e-5 * np.max(np.abs(ref_g)) + 1e-8, name
        off += n


@pytest.mark.parametrize("clip", [None, 0.05])
def test_clipped_adam_steps_follow_torch(clip) -> None:
    """Five optimiser steps (Adam, coupled L2, with and without a clip that binds) end where
    ``torch.optim.Adam`` + ``clip_grad_norm_`` end, to float32 rounding."""
    model, ref = _model(1), _model(1)
    config = TrainConfig(lr=5e-3, weight_decay=1e-3, grad_clip=clip)
    step = CompiledGRU(gru_spec(model), config, lambda w: load_gru_weights(model, *w))
    opt = torch.optim.Adam(ref.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    for k in range(5):
        x, y, m = _batch(k)
        step.step(x, y, m)
        opt.zero_grad()
        loss = _masked_mse(ref(torch.from_numpy(x))[0], torch.from_numpy(y),
                           torch.from_numpy(m))
        loss.backward()
        if clip is not None:
            norm = torch.nn.utils.clip_grad_norm_(ref.parameters(), clip)
            assert float(norm) > clip  # the clip binds
        opt.step()
    step.write()
    moved = np.abs(_packed(ref, "data") - _packed(_model(1), "data")).max()
    assert moved > 1e-3
    np.testing.assert_allclose(_packed(model, "data"), _packed(ref, "data"), rtol=0,
                               atol=2e-4 * moved)


def test_written_weights_run_in_torch_and_the_inference_scan_alike() -> None:
    """After training the torch module holds the weights: its GRU states equal the compiled
    float64 inference scan's (:func:`gru_scan`, whose cell the training step shares)."""
    model = _model(2)
    step = CompiledGRU(gru_spec(model), TrainConfig(lr=1e-2),
                       lambda w: load_gru_weights(model, *w))
    for k in range(3):
        step.step(*_batch(k))
    step.write()
    x, _, _ = _batch(9)
    net = gru_spec(model)
    gi = net.gates.layers[0]
    a = np.tanh(x[0].astype(np.float64) @ gi.weight + gi.bias)
    g = a @ net.gates.layers[1].weight + net.gates.layers[1].bias
    hs = gru_scan(g, np.zeros(net.hidden), net.w_hh, net.b_hh)
    with torch.no_grad():
        seq, _ = model.gru(model.projection(torch.from_numpy(x[:1])))
    np.testing.assert_allclose(hs, seq[0].numpy(), atol=2e-5)


def test_training_with_the_compiled_step_learns_and_is_deterministic() -> None:
    rng = np.random.default_rng(3)
    seqs = []
    for _ in range(4):
        x = rng.standard_normal((300, F)).astype(np.float32)
        y = np.tanh(x[:, 0] - 0.5 * np.roll(x[:, 3], 1)).astype(np.float32)
        seqs.append(SequenceData(x, y, np.ones(300, dtype=bool)))
    config = TrainConfig(epochs=6, batch_size=4, lr=1e-2, grad_clip=1.0, progress=False)

    def run() -> tuple[list[float], np.ndarray]:
        model = _model(4)
        step = CompiledGRU(gru_spec(model), config, lambda w: load_gru_weights(model, *w))
        with thread_limit(1):
            hist = train_sequence(model, seqs, seqs[:1], config, chunk_len=50, burn_in=5,
                                  rng=np.random.default_rng(0), compiled=step)
        return hist.train_loss, _packed(model, "data")

    (loss_a, w_a), (loss_b, w_b) = run(), run()
    assert loss_a[-1] < 0.5 * loss_a[0]
    assert loss_a == loss_b
    np.testing.assert_array_equal(w_a, w_b)


def test_a_compiled_step_refuses_another_loss() -> None:
    model = _model()
    step = CompiledGRU(gru_spec(model), TrainConfig(), lambda w: None)
    x, y, _ = _batch()
    seqs = [SequenceData(x[0], y[0], np.ones(T, dtype=bool))]
    with pytest.raises(ConfigError, match="compiled step"):
        train_sequence(model, seqs, None, TrainConfig(epochs=1), chunk_len=10,
                       loss=lambda p, y, m: torch.sum(p), compiled=step)
