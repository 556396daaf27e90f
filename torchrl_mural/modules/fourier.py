"""Random (or learned) Fourier features of low-dimensional inputs, for actors, critics and classifiers.

ReLU MLPs on raw 2-D coordinates fit high-frequency functions (a value that jumps across a 0.3-wide maze wall)
exponentially slowly -- the spectral bias of Tancik et al. (NeurIPS 2020) and Yang, Ajay & Agrawal (ICLR 2022).
Prepending ``sin(x B), cos(x B)`` with Gaussian frequencies ``B ~ N(0, sigma^2)`` is a one-line change at the input
that removes most of it; ``learnable=True`` trains ``B`` as Li & Pathak's learned Fourier features (NeurIPS 2021).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn
from torchrl.data import TensorSpec

__all__ = ["FourierFeatures", "EncodedMLP"]


def _positive_int(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}.")
    return value


class FourierFeatures(nn.Module):
    """``x [..., in_features] -> [x, sin(x_D B), cos(x_D B)]``, with ``x_D`` the encoded dims of ``x``.

    ``B`` is a ``[len(dims), num_features]`` matrix of frequencies drawn from ``N(0, sigma^2)`` by a generator
    seeded with ``seed``, so two modules built with the same arguments are identical (the actor's and the critic's
    encodings, a resumed run). There is no ``2 pi`` factor: ``sigma`` is in radians per input unit (the maze arena
    is ``[-4, 4]^2``; ``sigma = 1`` resolves features of about a unit). A fixed ``B`` is a buffer, a learned one a
    parameter; either way it is in :meth:`state_dict`.

    Args:
        in_features (int): the input's last dimension.
        num_features (int): number of frequencies; the output has ``2 * num_features`` more columns than the
            input (or exactly that many with ``include_input=False``). Defaults to ``32``.

    Keyword Args:
        sigma (float): standard deviation of the frequencies. Defaults to ``1.0``.
        dims (sequence of int, optional): which input dims are encoded (e.g. only ``(x, y)`` of a longer state);
            all by default.
        learnable (bool): train ``B`` with the network. Defaults to ``False``.
        include_input (bool): keep the raw input in front of the features. Defaults to ``True``.
        seed (int): seed of the frequency draw. Defaults to ``0``.

    Examples:
        >>> enc = FourierFeatures(2, 16, sigma=1.0, seed=0)
        >>> enc(torch.zeros(5, 2)).shape
        torch.Size([5, 34])
        >>> enc.out_features
        34
        >>> torch.equal(FourierFeatures(2, 16, seed=0).frequencies, enc.frequencies)
        True
    """

    def __init__(
        self,
        in_features: int,
        num_features: int = 32,
        *,
        sigma: float = 1.0,
        dims: Sequence[int] | None = None,
        learnable: bool = False,
        include_input: bool = True,
        seed: int = 0,
    ) -> None:
        super().__init__()
        self.in_features = _positive_int("in_features", in_features)
        self.num_features = _positive_int("num_features", num_features)
        if isinstance(sigma, bool) or not isinstance(sigma, (int, float)) or not sigma > 0 or sigma == float("inf"):
            raise ValueError(f"sigma must be a finite positive number, got {sigma!r}.")
        dims = list(range(in_features)) if dims is None else [int(d) for d in dims]
        if not dims or len(set(dims)) != len(dims) or any(not 0 <= d < in_features for d in dims):
            raise ValueError(
                f"dims must be distinct indices in [0, {in_features}) (the input dims to encode), got {dims!r}."
            )
        self.sigma = float(sigma)
        self.include_input = bool(include_input)
        self.register_buffer("dims", torch.tensor(dims, dtype=torch.long), persistent=False)
        generator = torch.Generator().manual_seed(int(seed))
        frequencies = torch.randn(len(dims), num_features, generator=generator) * self.sigma
        if learnable:
            self.frequencies = nn.Parameter(frequencies)
        else:
            self.register_buffer("frequencies", frequencies)

    @classmethod
    def from_spec(cls, spec: TensorSpec, num_features: int = 32, **kwargs) -> FourierFeatures:
        """Size the encoding from an observation spec (its last dim); float specs only.

        Examples:
            >>> from torchrl.data import Bounded
            >>> FourierFeatures.from_spec(Bounded(-4.0, 4.0, shape=(2,)), 8).out_features
            18
        """
        if not spec.dtype.is_floating_point:
            raise ValueError(f"FourierFeatures encodes float observations; the spec has dtype {spec.dtype}.")
        if len(spec.shape) == 0:
            raise ValueError("FourierFeatures needs a spec with a feature dimension, got a scalar spec.")
        return cls(int(spec.shape[-1]), num_features, **kwargs)

    @property
    def out_features(self) -> int:
        return 2 * self.num_features + (self.in_features if self.include_input else 0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[-1] != self.in_features:
            raise ValueError(f"FourierFeatures expects inputs [..., {self.in_features}], got shape {tuple(x.shape)}.")
        z = x.index_select(-1, self.dims).to(self.frequencies.dtype) @ self.frequencies
        features = [torch.sin(z), torch.cos(z)]
        if self.include_input:
            features.insert(0, x.to(z.dtype))
        return torch.cat(features, dim=-1)

    def extra_repr(self) -> str:
        learned = isinstance(self.frequencies, nn.Parameter)
        return (
            f"in_features={self.in_features}, num_features={self.num_features}, sigma={self.sigma}, "
            f"dims={self.dims.tolist()}, learnable={learned}, include_input={self.include_input}"
        )


class EncodedMLP(nn.Module):
    """``net(cat(encoder(first input), *other inputs))``: an encoded observation next to raw inputs.

    A critic ``Q(s, a)`` encodes the state but not the action; TorchRL's ``ValueOperator`` passes its ``in_keys``
    as positional inputs, which this module takes in the same order.

    Args:
        encoder (nn.Module): applied to the first input (e.g. :class:`FourierFeatures`).
        net (nn.Module): applied to the concatenation along the last dim.

    Examples:
        >>> from torchrl.modules import MLP
        >>> q = EncodedMLP(FourierFeatures(2, 4), MLP(in_features=10 + 2, out_features=1, num_cells=[8]))
        >>> q(torch.zeros(3, 2), torch.zeros(3, 2)).shape
        torch.Size([3, 1])
    """

    def __init__(self, encoder: nn.Module, net: nn.Module) -> None:
        super().__init__()
        self.encoder = encoder
        self.net = net

    def forward(self, first: torch.Tensor, *rest: torch.Tensor) -> torch.Tensor:
        encoded = self.encoder(first)
        if rest:
            encoded = torch.cat([encoded, *(r.to(encoded.dtype) for r in rest)], dim=-1)
        return self.net(encoded)
