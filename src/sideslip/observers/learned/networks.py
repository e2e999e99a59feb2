"""Network architectures of the learned observers (``nn.Module``s: architecture only).

The modules know nothing of devices, files, channels or normalisation statistics: they map
already standardised inputs to a standardised β. The observers (:mod:`.mlp`, :mod:`.gru`) own
the statistics, the training loop (:mod:`sideslip.training.loop`) owns the device.

* :class:`HybridMLP` — the paper's proposal (Bou Ghosn et al., Section V-B, Fig. 5): stage 1 is
  dense 16-32-64-128 with tanh, its 128 outputs are concatenated with the kinematic side-slip
  angle β_kin(k) (eq. 1), stage 2 is dense 32-16 with tanh, then a linear output. With
  ``kin_stage=1`` β_kin is appended to the measurements at the input of stage 1 instead (the
  paper's ablation, "up to 18 % higher testing errors").
* :class:`HybridGRU` — the hybrid recurrent baseline of Graber et al., "A hybrid approach to
  side-slip angle estimation with recurrent neural networks and kinematic vehicle models",
  IEEE T-IV 4(1), 2019: dense input projection -> GRU -> dense regression head.

Initialisation: Xavier/Glorot uniform for every weight matrix (gain 1, Glorot & Bengio 2010:
the paper says "Xavier initialization"), zero biases. The GRU's recurrent matrices get the same
Xavier init per gate block.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from ...errors import ArtifactError
from .spec import (
    CausalConv,
    CausalConvLayer,
    DenseChain,
    DenseLayer,
    GRUNet,
    TCNNet,
    TCNShape,
    mirror_combine,
)

#: The paper's layer sizes (Section V-B).
PAPER_STAGE1: tuple[int, ...] = (16, 32, 64, 128)
PAPER_STAGE2: tuple[int, ...] = (32, 16)
#: The torch function of each activation a :class:`~.spec.TCNShape` names.
_ACTIVATIONS = {"tanh": torch.tanh}


def xavier_init_(module: nn.Module) -> None:
    """Xavier-uniform weights (gain 1), zero biases, for every Linear and GRU in ``module``."""
    for m in module.modules():
        if isinstance(m, nn.Linear):
            nn.init.xavier_uniform_(m.weight)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.GRU):
            for name, p in m.named_parameters():
                if name.startswith("weight"):
                    # one Xavier init per gate block (r, z, n), each (hidden, in)
                    for block in p.data.chunk(3, dim=0):
                        nn.init.xavier_uniform_(block)
                else:
                    nn.init.zeros_(p)


def _dense_tanh(sizes: Sequence[int], n_in: int) -> tuple[nn.Sequential, int]:
    layers: list[nn.Module] = []
    for n_out in sizes:
        layers += [nn.Linear(n_in, int(n_out)), nn.Tanh()]
        n_in = int(n_out)
    return nn.Sequential(*layers), n_in


class HybridMLP(nn.Module):
    """The hybrid MLP: ``β̂ = out(stage2([stage1(x), β_kin]))`` (paper Fig. 5).

    Parameters
    ----------
    n_inputs:
        Number of (standardised) measurement inputs at step k (8 with wheel speeds, 5 with a
        speed channel instead).
    stage1, stage2:
        Hidden sizes of the two stages, each layer followed by tanh.
    kin_stage:
        2 (paper): β_kin joins the output of stage 1; 1 (ablation): β_kin is appended to the
        measurements at the input of stage 1.

    ``forward(x, beta_kin)`` takes ``x`` of shape (n, n_inputs) and ``beta_kin`` of shape (n, 1)
    (both standardised) and returns (n,) standardised β̂.
    """

    def __init__(self, n_inputs: int, stage1: Sequence[int] = PAPER_STAGE1,
                 stage2: Sequence[int] = PAPER_STAGE2, kin_stage: int = 2) -> None:
        super().__init__()
        if kin_stage not in (1, 2):
            raise ValueError(f"kin_stage must be 1 or 2, got {kin_stage!r}")
        if not stage1 or not stage2:
            raise ValueError(f"both stages need at least one layer, got stage1={list(stage1)}, "
                             f"stage2={list(stage2)}")
        self.n_inputs = int(n_inputs)
        self.kin_stage = int(kin_stage)
        self.stage1, n1 = _dense_tanh(stage1, self.n_inputs + (1 if kin_stage == 1 else 0))
        self.stage2, n2 = _dense_tanh(stage2, n1 + (1 if kin_stage == 2 else 0))
        self.output = nn.Linear(n2, 1)
        xavier_init_(self)

    def forward(self, x: torch.Tensor, beta_kin: torch.Tensor) -> torch.Tensor:
        if self.kin_stage == 1:
            h = self.stage2(self.stage1(torch.cat([x, beta_kin], dim=-1)))
        else:
            h = self.stage2(torch.cat([self.stage1(x), beta_kin], dim=-1))
        return self.output(h).squeeze(-1)

    def linear_layers(self) -> list[nn.Linear]:
        """The dense layers in order (stage 1, stage 2, output)."""
        return [m for m in (*self.stage1, *self.stage2, self.output) if isinstance(m, nn.Linear)]

    @property
    def inject_layer(self) -> int:
        """Index (into :meth:`linear_layers`) of the layer whose input includes β_kin."""
        return 0 if self.kin_stage == 1 else len(self.stage1) // 2


class HybridGRU(nn.Module):
    """Graber et al. (2019) style recurrent observer: projection -> GRU -> head.

    ``forward(x, h0=None)``: ``x`` (batch, time, n_inputs) standardised features, ``h0``
    (1, batch, hidden) or None (zeros). Returns (β̂ (batch, time) standardised, h_n).
    """

    def __init__(self, n_inputs: int, hidden: int = 64, projection: int = 64,
                 head: Sequence[int] = (32,)) -> None:
        super().__init__()
        self.n_inputs = int(n_inputs)
        self.projection = nn.Sequential(nn.Linear(self.n_inputs, int(projection)), nn.Tanh())
        self.gru = nn.GRU(int(projection), int(hidden), num_layers=1, batch_first=True)
        self.head, n = _dense_tanh(head, int(hidden))
        self.output = nn.Linear(n, 1)
        xavier_init_(self)

    def forward(self, x: torch.Tensor,
                h0: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        seq, h_n = self.gru(self.projection(x), h0)
        return self.output(self.head(seq)).squeeze(-1), h_n


class HybridTCN(nn.Module):
    """A causal dilated TCN with a two-output head, optionally mirror-symmetric: the torch
    reading of a :class:`~.spec.TCNShape` (:attr:`shape`; :meth:`of` builds one from it).

    ``forward(x)``: ``x`` (batch, time, n_inputs) standardised features. Conv layer i
    (:attr:`TCNShape.convs <.spec.TCNShape.convs>`) is a Conv1d of its kernel and dilation
    padded by its history (k − 1)·d on the left only (the output at t sees t and earlier),
    then the activation, plus its input where it is residual. The head (:attr:`TCNShape.dense
    <.spec.TCNShape.dense>`) gives (μ, log σ) per step. With ``mirror = (signs, source)``
    (:func:`sideslip.signals.mirror.mirror_columns` over the input columns) the network f is
    made symmetric by construction, :func:`~.spec.mirror_combine`: μ(x) = (f_μ(x) −
    f_μ(S·x))/2 is odd, log σ(x) = (f_σ(x) + f_σ(S·x))/2 even. The bias of the μ output cancels
    in that difference; with ``even_offset`` it is added back, μ + b_μ: one learned constant
    that is even under S (an offset of the log that does not change sign with the turn
    direction, which an odd network cannot carry).
    Returns (batch, time, 2).
    """

    mirror_signs: torch.Tensor
    mirror_source: torch.Tensor

    def __init__(self, n_inputs: int | TCNShape,
                 mirror: tuple[NDArray[np.float64], NDArray[np.int64]] | None = None,
                 **shape: Any) -> None:
        """``n_inputs``: the whole :class:`~.spec.TCNShape`, or its number of inputs and, in
        ``shape``, its other fields (their defaults where not given; ``symmetric`` is whether
        there is a ``mirror`` map)."""
        super().__init__()
        if not isinstance(n_inputs, TCNShape):
            n_inputs = TCNShape(int(n_inputs), symmetric=mirror is not None, **shape)
        self.shape = n_inputs
        if self.shape.symmetric != (mirror is not None):
            raise ValueError(f"a {'symmetric' if self.shape.symmetric else 'plain'} TCN shape "
                             f"needs {'a' if self.shape.symmetric else 'no'} mirror map")
        if any(not act for _, _, act in self.shape.dense[:-1]):
            raise ValueError(f"HybridTCN: every head layer but the output has the activation, "
                             f"not {self.shape}")
        sh = self.shape
        self.act = _ACTIVATIONS[sh.activation]
        convs = [nn.Conv1d(c.n_in, c.n_out, c.kernel, dilation=c.dilation) for c in sh.convs]
        self.convs = nn.ModuleList(convs)
        self._conv_list = convs
        self.head, _ = _dense_tanh(sh.head, sh.channels)
        self.output = nn.Linear(*sh.dense[-1][:2])
        n = sh.n_inputs
        signs, source = mirror if mirror is not None else (np.ones(n), np.arange(n))
        self.register_buffer("mirror_signs", torch.as_tensor(signs, dtype=torch.float32))
        self.register_buffer("mirror_source", torch.as_tensor(source, dtype=torch.long))
        xavier_init_(self)
        for c in convs:
            nn.init.xavier_uniform_(c.weight)
            if c.bias is not None:
                nn.init.zeros_(c.bias)

    def _branch(self, x: torch.Tensor) -> torch.Tensor:
        a = x.transpose(1, 2)  # (batch, channels, time)
        for conv, geometry in zip(self._conv_list, self.shape.convs, strict=True):
            y = self.act(conv(nn.functional.pad(a, (geometry.history, 0))))
            a = a + y if geometry.residual else y
        return self.output(self.head(a.transpose(1, 2)))

    def conv_layers(self) -> list[tuple[nn.Conv1d, CausalConv]]:
        """The conv layers with their geometry (:attr:`TCNShape.convs <.spec.TCNShape.convs>`),
        in order."""
        return list(zip(self._conv_list, self.shape.convs, strict=True))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self._branch(x)
        if not self.shape.symmetric:
            return out
        mirrored = self._branch(x[..., self.mirror_source] * self.mirror_signs)
        return torch.stack(mirror_combine(out, mirrored, self.output.bias[0]
                                          if self.shape.even_offset else None), dim=-1)


# ------------------------------------------------------------------ the one description
def _dense(linear: nn.Linear, tanh: bool) -> DenseLayer:
    return DenseLayer(linear.weight.detach().cpu().numpy().astype(np.float64).T,
                      linear.bias.detach().cpu().numpy().astype(np.float64), tanh)


def _chain(seq: nn.Sequential, output: nn.Linear | None) -> list[DenseLayer]:
    """The ``Linear`` layers of a ``[Linear, Tanh]*`` sequence (tanh), then ``output`` (linear)."""
    mods = list(seq)
    nexts = [*mods[1:], None][:len(mods)]  # an empty sequence (no hidden layer): none
    layers = [_dense(m, isinstance(nxt, nn.Tanh))
              for m, nxt in zip(mods, nexts, strict=True) if isinstance(m, nn.Linear)]
    if output is not None:
        layers.append(_dense(output, False))
    return layers


def mlp_spec(model: HybridMLP) -> DenseChain:
    """The :class:`~.spec.DenseChain` of a :class:`HybridMLP` (weights as float64 copies):
    stage 1, stage 2, output; β_kin joins the input of :attr:`HybridMLP.inject_layer`."""
    layers = _chain(model.stage1, None) + _chain(model.stage2, model.output)
    return DenseChain(tuple(layers), model.inject_layer)


def load_mlp_spec(model: HybridMLP, chain: DenseChain) -> None:
    """Write the weights of ``chain`` (e.g. after training) into ``model``'s layers."""
    linears = model.linear_layers()
    if len(linears) != len(chain.layers):
        raise ValueError(f"chain of {len(chain.layers)} layers for a network of {len(linears)}")
    with torch.no_grad():
        for lin, layer in zip(linears, chain.layers, strict=True):
            lin.weight.copy_(torch.from_numpy(np.ascontiguousarray(layer.weight.T)))
            lin.bias.copy_(torch.from_numpy(layer.bias))


def gru_spec(model: HybridGRU) -> GRUNet:
    """The :class:`~.spec.GRUNet` of a :class:`HybridGRU`: gates = [projection (tanh),
    input gates W_ih (linear)], the recurrent W_hh, b_hh, and the head (tanh layers, output)."""
    def param(name: str) -> NDArray[np.float64]:
        return model.gru.get_parameter(name).detach().cpu().numpy().astype(np.float64)

    gates = DenseChain((*_chain(model.projection, None),
                        DenseLayer(param("weight_ih_l0").T, param("bias_ih_l0"), False)))
    return GRUNet(gates=gates, w_hh=param("weight_hh_l0").T, b_hh=param("bias_hh_l0"),
                  head=DenseChain(tuple(_chain(model.head, model.output))))


def load_gru_weights(model: HybridGRU, gates: Sequence[tuple[NDArray[Any], NDArray[Any]]],
                     w_hh: NDArray[Any], b_hh: NDArray[Any],
                     head: Sequence[tuple[NDArray[Any], NDArray[Any]]]) -> None:
    """Write weights in :func:`gru_spec`'s layout (e.g. after compiled training: ``gates`` =
    [projection, input gates], each (W (n_in, n_out), b), ``w_hh`` (H, 3H), the ``head``'s
    layers then the output) into ``model``."""
    proj = [m for m in model.projection if isinstance(m, nn.Linear)]
    heads = [m for m in model.head if isinstance(m, nn.Linear)] + [model.output]
    if len(gates) != len(proj) + 1 or len(head) != len(heads):
        raise ValueError(f"GRU weights of {len(gates)} gate and {len(head)} head layers for "
                         f"a network of {len(proj) + 1} and {len(heads)}")

    def put(dst: torch.Tensor, src: NDArray[Any]) -> None:
        dst.copy_(torch.from_numpy(np.ascontiguousarray(src)).to(dst.dtype))

    with torch.no_grad():
        for lin, (w, b) in zip(proj + heads, [*gates[:-1], *head], strict=True):
            put(lin.weight, np.asarray(w).T)
            put(lin.bias, b)
        g = model.gru.get_parameter
        put(g("weight_ih_l0"), np.asarray(gates[-1][0]).T)
        put(g("bias_ih_l0"), gates[-1][1])
        put(g("weight_hh_l0"), np.asarray(w_hh).T)
        put(g("bias_hh_l0"), b_hh)


def tcn_spec(model: HybridTCN) -> TCNNet:
    """The :class:`~.spec.TCNNet` of a :class:`HybridTCN` (one branch; the mirror is the
    observer's): its shape, and each Conv1d weight (out, in, k) stacked by the geometry's
    lags — Conv1d tap j multiplies the input at lag (k − 1 − j)·d."""
    layers = []
    for conv, geometry in model.conv_layers():
        w = conv.weight.detach().cpu().numpy().astype(np.float64)  # (out, in, k)
        k = geometry.kernel
        stacked = np.concatenate([w[:, :, k - 1 - lag // geometry.dilation].T
                                  for lag in geometry.lags], axis=0)
        bias = conv.bias
        assert bias is not None
        layers.append(CausalConvLayer(geometry, DenseLayer(
            stacked, bias.detach().cpu().numpy().astype(np.float64), True)))
    even = float(model.output.bias[0].detach().cpu()) if model.shape.even_offset else 0.0
    return TCNNet(model.shape, tuple(layers),
                  DenseChain(tuple(_chain(model.head, model.output))), even)


def state_arrays(model: torch.nn.Module, prefix: str = "net.") -> dict[str, NDArray[Any]]:
    """The module's weights as NumPy arrays (what an artifact stores)."""
    return {prefix + k: v.detach().cpu().numpy().copy() for k, v in model.state_dict().items()}


def load_state_arrays(model: torch.nn.Module, arrays: Mapping[str, NDArray[Any]],
                      prefix: str = "net.") -> None:
    """Load weights stored by :func:`state_arrays`; ArtifactError on any mismatch."""
    state = {k[len(prefix):]: torch.from_numpy(np.array(v)) for k, v in arrays.items()
             if k.startswith(prefix)}
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    extra = sorted(set(state) - set(expected))
    bad = [f"{k}: {tuple(state[k].shape)} vs {tuple(v.shape)}" for k, v in expected.items()
           if k in state and tuple(state[k].shape) != tuple(v.shape)]
    if missing or extra or bad:
        raise ArtifactError(f"artifact weights do not fit the configured network: missing "
                            f"{missing}, unexpected {extra}, shape mismatches {bad}")
    model.load_state_dict({k: v.to(expected[k].dtype) for k, v in state.items()})
