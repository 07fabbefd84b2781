"""Supervised fitting and validation of new weights."""

import numpy as np
import pytest

from aerolearn.learning.policy import Model, Normaliser, PolicyConfig, PolicyWeights
from aerolearn.learning.training import fit, renormalise, standardised_mse, validate

CFG = PolicyConfig()


def _data(n: int, seed: int, shift: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    pad = rng.uniform(-2, 2, size=(n, 2)) + shift
    yaw = rng.uniform(-0.5, 0.5, size=n)
    x = np.column_stack([pad, np.sin(yaw), np.cos(yaw), rng.uniform(0.5, 3.0, n)])
    y = np.column_stack([np.tanh(0.6 * pad[:, 0]), np.tanh(0.6 * pad[:, 1]),
                         0.3 * np.ones(n), -0.5 * yaw]) + 0.02 * rng.normal(size=(n, 4))
    return x, y


def test_loss_falls_over_epochs_and_result_is_finite() -> None:
    x, y = _data(1500, 0)
    res = fit(None, x, y, epochs=6, seed=0)
    losses = res.train_loss_per_epoch
    assert len(losses) == 6 and res.finite and res.reason == ""
    assert losses[-1] < 0.8 * losses[0]
    assert all(b < a for a, b in zip(losses, losses[1:], strict=False))
    assert np.isfinite(res.val_loss) and res.val_loss < losses[0]


def test_split_is_disjoint_and_sized() -> None:
    x, y = _data(1000, 1)
    res = fit(None, x, y, epochs=1, seed=3, val_fraction=0.2)
    assert len(res.val_index) == 200 and res.n_train == 800
    assert len(set(res.val_index.tolist())) == 200
    no_val = fit(None, x, y, epochs=1, seed=3, val_fraction=0.0)
    assert len(no_val.val_index) == 0 and no_val.n_train == 1000 and no_val.finite


def test_deterministic_given_seed() -> None:
    x, y = _data(600, 2)
    a, b = (fit(None, x, y, epochs=2, seed=5) for _ in range(2))
    c = fit(None, x, y, epochs=2, seed=6)
    assert a.train_loss_per_epoch == b.train_loss_per_epoch
    assert all(np.array_equal(p[0], q[0]) for p, q in zip(a.weights.layers, b.weights.layers,
                                                          strict=True))
    assert not np.array_equal(a.weights.layers[0][0], c.weights.layers[0][0])


def test_nan_in_data_fails_without_training() -> None:
    x, y = _data(300, 3)
    y[17, 2] = np.nan
    res = fit(None, x, y, epochs=2, seed=0)
    assert not res.finite and "NaN" in res.reason and res.weights is None
    with pytest.raises(ValueError, match="no model"):
        _ = res.model


def test_shape_errors_raise() -> None:
    x, y = _data(100, 4)
    with pytest.raises(ValueError, match="need X"):
        fit(None, x, y[:50], epochs=1)
    base = fit(None, x, y, epochs=1, seed=0).model
    with pytest.raises(ValueError, match="inputs"):
        fit(base, x[:, :4], y, epochs=1)


def test_finetune_keeps_the_original_normaliser_and_leaves_init_untouched() -> None:
    x, y = _data(800, 5)
    base = fit(None, x, y, epochs=2, seed=0).model
    before = [w.copy() for w, _ in base.weights.layers]
    x2, y2 = _data(800, 6, shift=3.0)  # the task moved: statistics change
    tuned = fit(base, np.vstack([x, x2]), np.vstack([y, y2]), epochs=2, seed=1)
    assert tuned.normaliser == base.normaliser
    assert all(np.array_equal(w, b) for (w, _), b in zip(base.weights.layers, before, strict=True))
    refit = fit(base, np.vstack([x, x2]), np.vstack([y, y2]), epochs=1, seed=1,
                refit_normaliser=True)
    assert refit.normaliser != base.normaliser and refit.finite


def test_renormalise_preserves_the_function() -> None:
    x, y = _data(500, 7)
    model = fit(None, x, y, epochs=1, seed=0).model
    x2, y2 = _data(500, 8, shift=2.0)
    moved = renormalise(model, Normaliser.fit(x2, 3.0 * y2 + 1.0))
    assert moved.normaliser != model.normaliser
    assert np.allclose(moved.predict(x2), model.predict(x2), atol=1e-4)


def test_validate_accepts_better_and_first_rejects_worse_and_non_finite() -> None:
    x, y = _data(1500, 9)
    res = fit(None, x, y, epochs=8, seed=0)
    good, xv, yv = res.model, x[res.val_index], y[res.val_index]
    weak = fit(None, x, y, epochs=1, seed=0).model
    first = validate(good, None, xv, yv, 0.1)
    assert first.accepted and np.isnan(first.val_loss_old)
    assert validate(good, weak, xv, yv, 0.1).accepted
    worse = validate(weak, good, xv, yv, 0.1)
    assert not worse.accepted and "worse than previous" in worse.reason
    assert worse.val_loss_new > worse.val_loss_old
    assert validate(weak, good, xv, yv, tolerance=100.0).accepted  # within a huge tolerance
    layers = list(good.weights.layers)
    layers[0] = (np.full_like(layers[0][0], np.inf), layers[0][1])
    broken = Model(CFG, PolicyWeights(tuple(layers)), good.normaliser)
    verdict = validate(broken, good, xv, yv, 0.1)
    assert not verdict.accepted and "NaN or inf" in verdict.reason


def test_validation_losses_share_the_candidates_scale() -> None:
    x, y = _data(400, 10)
    model = fit(None, x, y, epochs=1, seed=0).model
    double = Normaliser(model.normaliser.in_mean, model.normaliser.in_std,
                        model.normaliser.out_mean, tuple(2 * s for s in model.normaliser.out_std))
    assert standardised_mse(model, x, y, double) == pytest.approx(
        standardised_mse(model, x, y, model.normaliser) / 4)
