"""The fast MC-dropout estimator against a plain torch MC-dropout reference."""

import numpy as np
import pytest
import torch

from aerolearn.learning.policy import Model, Normaliser, PolicyConfig, PolicyNet, init_weights
from aerolearn.learning.training import fit
from aerolearn.learning.uncertainty import MCDropoutEstimator, draw_mask_bank


def _demo_data(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """States in a box and a smooth 'pilot' (move toward the pad, descend when close)."""
    rng = np.random.default_rng(seed)
    pad = rng.uniform(-2.0, 2.0, size=(n, 2))
    yaw = rng.uniform(-0.5, 0.5, size=n)
    alt = rng.uniform(0.5, 3.0, size=n)
    x = np.column_stack([pad, np.sin(yaw), np.cos(yaw), alt])
    dist = np.hypot(pad[:, 0], pad[:, 1])
    y = np.column_stack([
        np.tanh(0.6 * pad[:, 0]), np.tanh(0.6 * pad[:, 1]),
        0.4 * np.exp(-dist), -0.5 * yaw,
    ]) + 0.02 * rng.normal(size=(n, 4))
    return x, y


@pytest.fixture(scope="module")
def model() -> Model:
    cfg = PolicyConfig()
    x, y = _demo_data(400, 0)
    return Model(cfg, init_weights(cfg, 5, 4, seed=2), Normaliser.fit(x, y))


def _torch_samples(model: Model, x: np.ndarray, t: int, seed: int) -> np.ndarray:
    """Plain MC dropout: the state repeated T times through the train-mode torch net."""
    torch.manual_seed(seed)
    net = PolicyNet.from_weights(model.config, model.weights).train()
    xs = torch.tensor(model.normaliser.norm_x(x[None]), dtype=torch.float32).repeat(t, 1)
    with torch.no_grad():
        return model.normaliser.denorm_y(net(xs).numpy())


def _assert_agree(mean: np.ndarray, std: np.ndarray, ref: np.ndarray, t_fast: int) -> None:
    """Means and variances agree within 5 standard errors (SE from the reference samples)."""
    t_ref = len(ref)
    r_mean, r_var = ref.mean(0), ref.var(0, ddof=1)
    m4 = ((ref - r_mean) ** 4).mean(0)
    se_mean = np.sqrt(r_var / t_fast + r_var / t_ref)
    se_var = np.sqrt((m4 - r_var**2) / t_fast + (m4 - r_var**2) / t_ref)
    assert np.all(np.abs(mean - r_mean) < 5 * se_mean), (mean, r_mean, se_mean)
    assert np.all(np.abs(std**2 - r_var) < 5 * se_var), (std**2, r_var, se_var)


def test_agrees_with_batched_torch_mc_dropout(model: Model) -> None:
    x, _ = _demo_data(3, 7)
    est = MCDropoutEstimator(model, samples=4000, seed=11)
    for i, row in enumerate(x):
        e = est.estimate(row)
        _assert_agree(np.array(e.mean), np.array(e.std), _torch_samples(model, row, 4000, i), 4000)


def test_agrees_with_a_per_pass_torch_loop(model: Model) -> None:
    x, _ = _demo_data(1, 8)
    net = PolicyNet.from_weights(model.config, model.weights).train()
    xt = torch.tensor(model.normaliser.norm_x(x), dtype=torch.float32)
    torch.manual_seed(0)
    with torch.no_grad():
        ref = np.stack([net(xt)[0].numpy() for _ in range(1000)])
    e = MCDropoutEstimator(model, seed=5).estimate(x[0])  # T = 1000, the paper's setting
    _assert_agree(np.array(e.mean), np.array(e.std), model.normaliser.denorm_y(ref), 1000)


def test_scalar_uncertainty_is_sum_of_translational_variances(model: Model) -> None:
    e = MCDropoutEstimator(model, version=7).estimate(_demo_data(1, 3)[0][0])
    assert e.uncertainty == pytest.approx(sum(s * s for s in e.std[:3]), rel=1e-6)
    assert e.version == 7 and len(e.mean) == 4


def test_no_dropout_gives_zero_std_and_the_deterministic_output(model: Model) -> None:
    x = _demo_data(5, 4)[0]
    for cfg in (PolicyConfig(dropout_p=0.0), PolicyConfig(dropout_layers=0)):
        m = Model(cfg, model.weights, model.normaliser)
        b = MCDropoutEstimator(m).estimate_batch(x)
        assert np.all(b.std < 1e-6) and np.all(b.uncertainty < 1e-10)
        assert np.allclose(b.mean, m.predict(x), atol=1e-5)


def test_bank_and_fresh_masks_have_the_same_sampling_distribution(model: Model) -> None:
    """Across independent banks the estimate varies exactly as across fresh draws."""
    x = _demo_data(1, 9)[0][0]
    t, k = 250, 60
    bank = MCDropoutEstimator(model, samples=t, masks="bank", seed=1)
    fresh = MCDropoutEstimator(model, samples=t, masks="fresh", seed=2)
    b_vals, f_vals = [], []
    for _ in range(k):
        bank.refresh_masks()
        b_vals.append(bank.estimate(x).mean[0])
        f_vals.append(fresh.estimate(x).mean[0])
    b_vals, f_vals = np.array(b_vals), np.array(f_vals)
    se = np.sqrt(b_vals.var(ddof=1) / k + f_vals.var(ddof=1) / k)
    assert abs(b_vals.mean() - f_vals.mean()) < 5 * se
    assert 0.5 < b_vals.std(ddof=1) / f_vals.std(ddof=1) < 2.0
    sigma = fresh.estimate(x).std[0]  # MC error of the mean should be σ/√T
    assert 0.6 < f_vals.std(ddof=1) / (sigma / np.sqrt(t)) < 1.6


def test_bank_is_frozen_until_refreshed_fresh_is_not(model: Model) -> None:
    x = _demo_data(1, 10)[0][0]
    bank = MCDropoutEstimator(model, seed=1)
    first = bank.estimate(x)
    assert bank.estimate(x) == first
    bank.refresh_masks()
    assert bank.estimate(x).mean != first.mean
    fresh = MCDropoutEstimator(model, masks="fresh", seed=1)
    assert fresh.estimate(x).mean != fresh.estimate(x).mean


def test_batch_matches_single_estimates_on_the_same_bank(model: Model) -> None:
    x = _demo_data(6, 11)[0]
    est = MCDropoutEstimator(model, seed=3)
    batch = est.estimate_batch(x)
    for i, row in enumerate(x):
        e = est.estimate(row)
        assert np.allclose(batch.mean[i], e.mean, atol=1e-6)
        assert np.allclose(batch.std[i], e.std, atol=1e-6)
        assert batch.uncertainty[i] == pytest.approx(e.uncertainty, rel=1e-5)


def test_with_model_shares_the_bank_and_carries_the_version(model: Model) -> None:
    x = _demo_data(1, 12)[0][0]
    est = MCDropoutEstimator(model, version=1, seed=3)
    swapped = est.with_model(model, version=2)
    a, b = est.estimate(x), swapped.estimate(x)
    assert (a.mean, a.std, a.version, b.version) == (b.mean, b.std, 1, 2)
    with pytest.raises(ValueError, match="architecture"):
        other = Model(PolicyConfig(dropout_p=0.1), model.weights, model.normaliser)
        est.with_model(other, 3)


def test_rejects_wrong_state_length(model: Model) -> None:
    with pytest.raises(ValueError, match="expects 5"):
        MCDropoutEstimator(model).estimate((1.0, 2.0, 3.0, 4.0))


def test_mask_bank_keep_rate() -> None:
    bank = draw_mask_bank(np.random.default_rng(0), 1000, (130, 72), keep=0.75)
    assert [m.shape for m in bank.masks] == [(1000, 130), (1000, 72)]
    assert set(np.unique(bank.masks[0])) == {0.0, 1.0}
    assert bank.masks[0].mean() == pytest.approx(0.75, abs=0.01)
    assert not bank.masks[0].flags.writeable


def test_uncertainty_is_larger_far_from_the_training_data() -> None:
    """Measured ratio here ≈ 1.5; pad distance alone raises it only ~1.2x, altitude more."""
    x, y = _demo_data(3000, 1)
    res = fit(None, x, y, epochs=15, seed=0)
    est = MCDropoutEstimator(res.model, seed=0)
    near = est.estimate_batch(_demo_data(200, 2)[0]).uncertainty
    far_x = _demo_data(200, 3)[0]
    far_x[:, :2] *= 8.0  # pad 8x farther than anything demonstrated
    far_x[:, 4] += 10.0  # and 10 m higher
    far = est.estimate_batch(far_x).uncertainty
    assert np.median(far) > 1.3 * np.median(near), (np.median(far), np.median(near))


def test_training_with_dropout_lowers_uncertainty_on_the_training_states() -> None:
    """The mechanism behind 'interventions reduce uncertainty': dropout training minimises
    (mean − y)² + Var_dropout on the states it sees, so continued training on a region lowers
    the MC-dropout spread there (and less so far away)."""
    x, y = _demo_data(3000, 1)
    short = fit(None, x, y, epochs=5, seed=0)
    long = fit(short.model, x, y, epochs=60, seed=0)
    on = _demo_data(300, 2)[0]
    u_short = MCDropoutEstimator(short.model, seed=0).estimate_batch(on).uncertainty
    u_long = MCDropoutEstimator(long.model, seed=0).estimate_batch(on).uncertainty
    assert np.mean(u_long) < 0.7 * np.mean(u_short), (np.mean(u_long), np.mean(u_short))
