"""FourierFeatures and EncodedMLP: values, shapes, specs, determinism, state_dict and bad input."""

from __future__ import annotations

import io

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical
from torchrl.modules import MLP, ValueOperator

from torchrl_mural.modules import EncodedMLP, FourierFeatures


def test_values_are_sin_and_cos_of_the_projected_encoded_dims():
    enc = FourierFeatures(3, 4, sigma=2.0, dims=[0, 2], seed=5)
    x = torch.randn(7, 3)
    z = x[:, [0, 2]] @ enc.frequencies
    expected = torch.cat([x, torch.sin(z), torch.cos(z)], -1)
    torch.testing.assert_close(enc(x), expected)
    assert enc.frequencies.shape == (2, 4) and enc.out_features == 3 + 8
    # sigma scales the frequencies of the same draw
    torch.testing.assert_close(FourierFeatures(3, 4, sigma=1.0, dims=[0, 2], seed=5).frequencies * 2.0, enc.frequencies)


def test_shapes_with_batch_dims_and_without_the_input():
    enc = FourierFeatures(2, 8, include_input=False)
    assert enc(torch.zeros(4, 5, 2)).shape == (4, 5, 16) and enc.out_features == 16
    # sin^2 + cos^2 = 1 per frequency: the features are bounded whatever the input scale
    out = enc(torch.randn(100, 2) * 50)
    torch.testing.assert_close(out[:, :8] ** 2 + out[:, 8:] ** 2, torch.ones(100, 8))


def test_deterministic_from_the_seed_and_seeds_differ():
    a, b, c = FourierFeatures(2, 16, seed=1), FourierFeatures(2, 16, seed=1), FourierFeatures(2, 16, seed=2)
    assert torch.equal(a.frequencies, b.frequencies) and not torch.equal(a.frequencies, c.frequencies)
    # the draw does not touch the global RNG (network inits elsewhere are unchanged)
    torch.manual_seed(0)
    before = torch.rand(3)
    torch.manual_seed(0)
    FourierFeatures(2, 16, seed=1)
    assert torch.equal(torch.rand(3), before)


@pytest.mark.parametrize("learnable", [False, True])
def test_state_dict_round_trip_through_a_weights_only_load(learnable):
    enc = FourierFeatures(2, 6, learnable=learnable, seed=3)
    buf = io.BytesIO()
    torch.save(enc.state_dict(), buf)
    buf.seek(0)
    other = FourierFeatures(2, 6, learnable=learnable, seed=99)
    other.load_state_dict(torch.load(buf, weights_only=True))
    assert torch.equal(other.frequencies, enc.frequencies)
    assert ("frequencies" in dict(enc.named_parameters())) is learnable
    assert ("frequencies" in dict(enc.named_buffers())) is not learnable


def test_learned_frequencies_get_gradients_and_fixed_ones_do_not():
    learned = FourierFeatures(2, 4, learnable=True)
    learned(torch.randn(5, 2)).sum().backward()
    assert learned.frequencies.grad is not None and learned.frequencies.grad.abs().sum() > 0
    assert list(FourierFeatures(2, 4).parameters()) == []


def test_from_spec_sizes_the_encoding_and_refuses_integer_specs():
    enc = FourierFeatures.from_spec(Bounded(-4.0, 4.0, shape=(10, 2)), 8, sigma=0.5)
    assert enc.in_features == 2 and enc.out_features == 18 and enc.sigma == 0.5
    with pytest.raises(ValueError, match="float observations"):
        FourierFeatures.from_spec(Categorical(4, shape=(1,)), 8)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"in_features": 0}, "in_features must be a positive integer"),
        ({"num_features": 0}, "num_features must be a positive integer"),
        ({"sigma": 0.0}, "sigma must be a finite positive number"),
        ({"sigma": float("inf")}, "sigma must be a finite positive number"),
        ({"dims": [0, 2]}, r"dims must be distinct indices in \[0, 2\)"),
        ({"dims": [1, 1]}, "dims must be distinct"),
    ],
)
def test_bad_arguments_name_themselves(kwargs, match):
    args = {"in_features": 2, "num_features": 4, **kwargs}
    with pytest.raises(ValueError, match=match):
        FourierFeatures(args.pop("in_features"), args.pop("num_features"), **args)


def test_wrong_input_width_is_a_clear_error():
    with pytest.raises(ValueError, match=r"expects inputs \[\.\.\., 2\], got shape \(3, 5\)"):
        FourierFeatures(2, 4)(torch.zeros(3, 5))


def test_encoded_mlp_encodes_the_first_input_only_inside_a_value_operator():
    enc = FourierFeatures(2, 4, seed=0)
    net = MLP(in_features=enc.out_features + 2, out_features=1, num_cells=[8])
    q = ValueOperator(EncodedMLP(enc, net), in_keys=["observation", "action"])
    td = TensorDict({"observation": torch.randn(5, 2), "action": torch.randn(5, 2)}, [5])
    out = q(td)["state_action_value"]
    torch.testing.assert_close(out, net(torch.cat([enc(td["observation"]), td["action"]], -1)))
