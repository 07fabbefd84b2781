"""Policy config, weights, normaliser and the torch network agree with each other."""

import pickle

import numpy as np
import pytest
import torch

from aerolearn.core.errors import ConfigError
from aerolearn.learning.policy import (
    Model,
    Normaliser,
    PolicyConfig,
    PolicyNet,
    PolicyWeights,
    init_weights,
)


def _data(n: int = 500, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 5)) * [2.0, 2.0, 0.7, 0.7, 1.5] + [0.0, 0.0, 0.0, 0.0, 3.0]
    y = rng.normal(size=(n, 4)) * [0.5, 0.5, 0.3, 0.2] + [0.1, 0.0, 0.2, 0.0]
    return x, y


def test_paper_defaults() -> None:
    cfg = PolicyConfig()
    assert (cfg.hidden, cfg.dropout_p, cfg.dropout_layers) == ((130, 72, 40), 0.25, 2)
    assert (cfg.activation, cfg.init, cfg.mc_samples) == ("tanh", "normal", 1000)


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [({"hidden": ()}, "hidden"), ({"hidden": (130, 0)}, "hidden[1]"),
     ({"dropout_p": 1.0}, "dropout_p"), ({"dropout_layers": 4}, "dropout_layers"),
     ({"mc_samples": 1}, "mc_samples"), ({"init_gain": 0.0}, "init_gain")],
)
def test_bad_config_names_the_key(kwargs: dict, key: str) -> None:
    with pytest.raises(ConfigError) as info:
        PolicyConfig(**kwargs)
    assert info.value.key == key


def test_init_is_normal_with_lecun_std_and_seeded() -> None:
    cfg = PolicyConfig()
    w = init_weights(cfg, 5, 4, seed=3)
    assert [lw.shape for lw, _ in w.layers] == [(130, 5), (72, 130), (40, 72), (4, 40)]
    w1 = w.layers[1][0]
    assert w1.std() == pytest.approx(1 / np.sqrt(130), rel=0.05)
    assert abs(w1.mean()) < 0.005
    assert all(not b.any() for _, b in w.layers)
    same = init_weights(cfg, 5, 4, seed=3)
    other = init_weights(cfg, 5, 4, seed=4)
    assert np.array_equal(same.layers[0][0], w.layers[0][0])
    assert not np.array_equal(other.layers[0][0], w.layers[0][0])


def test_normaliser_guards_zero_std_and_round_trips() -> None:
    x, y = _data()
    x[:, 2] = 0.25  # constant column (e.g. yaw never changed in the demonstrations)
    norm = Normaliser.fit(x, y)
    assert norm.in_std[2] == 1.0 and norm.in_mean[2] == pytest.approx(0.25)
    z = norm.norm_x(x)
    assert np.allclose(z[:, [0, 1, 3, 4]].std(0), 1.0)
    assert np.allclose(z.mean(0), 0.0, atol=1e-12)
    assert np.allclose(norm.denorm_y(norm.norm_y(y)), y)
    assert Normaliser.from_json(norm.to_json()) == norm


def test_normaliser_rejects_non_finite_or_zero_std() -> None:
    with pytest.raises(ValueError, match="non-finite"):
        Normaliser((np.nan,), (1.0,), (0.0,), (1.0,))
    with pytest.raises(ValueError, match="> 0"):
        Normaliser((0.0,), (0.0,), (0.0,), (1.0,))


def test_weights_are_read_only_copies_even_after_pickling() -> None:
    src = np.ones((3, 2))
    w = PolicyWeights(((src, np.zeros(3)), (np.ones((1, 3)), np.zeros(1))))
    src[0, 0] = 5.0
    assert w.layers[0][0][0, 0] == 1.0 and w.layers[0][0].dtype == np.float32
    back = pickle.loads(pickle.dumps(w))
    for ww in (w, back):
        with pytest.raises(ValueError, match="read-only"):
            ww.layers[0][0][0, 0] = 2.0
    assert PolicyWeights.from_tensors(w.to_tensors()).hidden == (3,)


def test_weights_reject_mismatched_shapes() -> None:
    with pytest.raises(ValueError, match="input width"):
        PolicyWeights(((np.ones((3, 2)), np.zeros(3)), (np.ones((1, 4)), np.zeros(1))))
    with pytest.raises(ValueError, match="unexpected tensor names"):
        PolicyWeights.from_tensors({"layer0.weight": np.ones((2, 2))})


def test_torch_net_matches_numpy_model_in_physical_units() -> None:
    cfg = PolicyConfig()
    x, y = _data()
    model = Model(cfg, init_weights(cfg, 5, 4, seed=1), Normaliser.fit(x, y))
    net = PolicyNet.from_weights(cfg, model.weights).eval()
    with torch.no_grad():
        out = net(torch.tensor(model.normaliser.norm_x(x[:20]), dtype=torch.float32)).numpy()
    assert np.allclose(model.normaliser.denorm_y(out), model.predict(x[:20]), atol=1e-5)
    back = net.export_weights()
    assert all(np.array_equal(a, b) for (a, _), (b, _) in zip(back.layers, model.weights.layers,
                                                              strict=True))


def test_explicit_masks_replace_dropout() -> None:
    cfg = PolicyConfig()
    net = PolicyNet.from_weights(cfg, init_weights(cfg, 5, 4, seed=1)).train()
    xb = torch.randn(8, 5)
    ones = [torch.ones(8, 130), torch.ones(8, 72)]
    with torch.no_grad():
        assert torch.allclose(net(xb, ones), net.eval()(xb))
        zeros = [torch.zeros(8, 130), torch.ones(8, 72)]
        out = net(xb, zeros)
    assert torch.allclose(out, out[0].expand_as(out))  # layer-1 input all dropped: same row


def test_model_rejects_mismatched_normaliser() -> None:
    cfg = PolicyConfig()
    with pytest.raises(ValueError, match="input width"):
        Model(cfg, init_weights(cfg, 5, 4, 0), Normaliser.identity(4, 4))
    with pytest.raises(ValueError, match="hidden"):
        small = PolicyConfig(hidden=(10,), dropout_layers=1)
        Model(small, init_weights(cfg, 5, 4, 0), Normaliser.identity(5, 4))


def test_output_std_floor_bounds_a_barely_used_axis() -> None:
    import numpy as np

    from aerolearn.learning.policy import Normaliser

    rng = np.random.default_rng(0)
    y = rng.normal(size=(1000, 4))
    y[:, 3] = 0.0
    y[::100, 3] = 0.02  # a pilot who (almost) never yaws
    free = Normaliser.fit(rng.normal(size=(1000, 5)), y)
    floored = Normaliser.fit(rng.normal(size=(1000, 5)), y, out_std_floor=(0.1, 0.1, 0.05, 0.08))
    assert free.out_std[3] < 0.01
    assert floored.out_std[3] == 0.08
    assert floored.out_std[:3] == free.out_std[:3]  # the used axes are untouched
    assert max(abs(v) for v in floored.norm_y(y)[:, 3]) < 0.3
