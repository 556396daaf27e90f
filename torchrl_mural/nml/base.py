"""The interface every success classifier of the package shares, and its input checks."""

from __future__ import annotations

import math

import torch
from torch import nn

__all__ = [
    "SuccessClassifier",
    "check_features",
    "check_fixed_encoder",
    "check_int",
    "check_labelled_sets",
    "check_positive",
]


def check_int(name: str, value: int, minimum: int = 1) -> int:
    """Raise ``ValueError`` naming ``name`` unless ``value`` is an integer (not a bool) >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}.")
    return value


def check_positive(name: str, value: float) -> float:
    """Raise ``ValueError`` naming ``name`` unless ``value`` is a finite number > 0."""
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}.")
    return value


def check_features(
    x: torch.Tensor, in_features: int, name: str = "x", device: torch.device | str | None = None
) -> torch.Tensor:
    """Check that ``x`` is a finite real tensor of shape ``[..., in_features]`` (on ``device`` when given).

    Integer tensors are cast to float (integer coordinates are states too); bool and complex are rejected.

    Raises:
        TypeError: if ``x`` is not a tensor, or is bool / complex.
        ValueError: naming ``name``, on a wrong last dimension, a wrong device or non-finite values.
    """
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor of shape [..., {in_features}], got {type(x).__name__}.")
    if x.ndim == 0 or x.shape[-1] != in_features:
        raise ValueError(f"{name} must have shape [..., {in_features}] (feature dimension last), got {tuple(x.shape)}.")
    if x.dtype == torch.bool or x.is_complex():
        raise TypeError(f"{name} must be a real (floating or integer) tensor, got dtype {x.dtype}.")
    if device is not None and x.device != torch.device(device):
        raise ValueError(
            f"{name} is on {x.device} but the classifier is on {torch.device(device)}; move it with .to()."
        )
    if not torch.is_floating_point(x):
        x = x.float()
    if not torch.isfinite(x).all():
        raise ValueError(f"{name} contains non-finite values (nan or inf).")
    return x


def check_labelled_sets(
    positives: torch.Tensor, negatives: torch.Tensor, in_features: int, device: torch.device | str | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Check the success examples and the visited states a classifier is fitted on: both ``[N, in_features]``,
    non-empty."""
    out = []
    for name, t in (("positives", positives), ("negatives", negatives)):
        t = check_features(t, in_features, name, device)
        if t.ndim != 2:
            raise ValueError(f"{name} must have shape [N, {in_features}], got {tuple(t.shape)}.")
        if t.shape[0] == 0:
            raise ValueError(f"{name} is empty: a success classifier needs at least one example of each class.")
        out.append(t)
    return out[0], out[1]


class SuccessClassifier(nn.Module):
    """Base class of the success classifiers: ``fit(positives, negatives) -> self`` and ``p_success(x)``.

    ``forward(x)`` returns ``p_success(x)``, so any classifier can be wrapped as a
    :class:`~tensordict.nn.TensorDictModule` with ``in_keys=["observation"], out_keys=["p_success"]``.

    Subclasses implement :meth:`fit` and :meth:`p_success`; ``p_success`` maps a tensor of shape ``[..., d]`` to
    probabilities of shape ``[...]`` in the open interval (0, 1).

    :meth:`state_dict` holds everything the outputs and a warm-started :meth:`fit` depend on: parameters and buffers,
    plus an extra state (torch's ``get_extra_state``) with the classifier's own ``optimizer`` state when it keeps
    one, and the tensors a subclass names in ``_extra_tensors`` (e.g. meta-NML's adaptation context). It saves and
    loads with ``torch.save`` / ``torch.load(weights_only=True)``.
    """

    in_features: int
    # The fit schedule a ClassifierTrainer uses unless told otherwise: optimisation steps per fit after the first,
    # and of the first fit (None: the classifier's fit takes no step count, e.g. exact counts).
    default_fit_steps: int | None = None
    default_initial_fit_steps: int | None = None

    def _extra_tensors(self) -> dict:
        """Tensor attributes (or ``None``) that the outputs depend on beyond parameters and buffers."""
        return {}

    def _set_extra_tensors(self, tensors: dict) -> None:
        if tensors:
            raise ValueError(f"{type(self).__name__} has no extra tensors, got {sorted(tensors)}.")

    def get_extra_state(self) -> dict:
        optimizer = getattr(self, "optimizer", None)
        return {
            "optimizer": optimizer.state_dict() if isinstance(optimizer, torch.optim.Optimizer) else None,
            "tensors": self._extra_tensors(),
        }

    def set_extra_state(self, state: dict) -> None:
        optimizer = getattr(self, "optimizer", None)
        if state.get("optimizer") is not None:
            if not isinstance(optimizer, torch.optim.Optimizer):
                raise ValueError(f"the state holds an optimizer state but this {type(self).__name__} has no optimizer.")
            optimizer.load_state_dict(state["optimizer"])
        self._set_extra_tensors(state.get("tensors", {}))

    def fit(self, positives: torch.Tensor, negatives: torch.Tensor, **kwargs) -> SuccessClassifier:
        raise NotImplementedError

    def p_success(self, x: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.p_success(x)

    @property
    def param_device(self) -> torch.device | None:
        """The device of the classifier's first parameter or buffer (``None`` when it has neither)."""
        for t in (*self.parameters(), *self.buffers()):
            return t.device
        return None


def check_fixed_encoder(encoder: nn.Module | None) -> nn.Module | None:
    """``encoder`` if it is ``None`` or a module without trainable parameters, else a clear error.

    The input encoding of a meta-NML classifier sits in front of the adapted MLP: the inner SGD step and the outer
    Adam only move the MLP, so a trainable encoder would silently stay at its initial values.
    """
    if encoder is None:
        return None
    if not isinstance(encoder, nn.Module):
        raise TypeError(f"input_encoder must be an nn.Module or None, got {type(encoder).__name__}.")
    trainable = [name for name, p in encoder.named_parameters() if p.requires_grad]
    if trainable:
        raise ValueError(
            f"input_encoder must be fixed (no trainable parameters), got trainable {trainable}; "
            "use FourierFeatures(..., learnable=False)."
        )
    return encoder
