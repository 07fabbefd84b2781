"""Policy input/output vectors: encodings, wrap-around, validation."""

import math
from pathlib import Path

import numpy as np
import pytest

from aerolearn.core.config import from_mapping
from aerolearn.core.errors import ConfigError
from aerolearn.core.types import VelocityCommand
from aerolearn.learning.features import (
    OUTPUT_NAMES,
    FeatureSpec,
    state_matrix,
    state_vector,
    wrap_angle_rad,
)


def test_sincos_has_five_named_inputs() -> None:
    spec = FeatureSpec("sincos")
    assert spec.yaw_encoding == "sincos"
    pad = ("pad_x_forward_m", "pad_y_right_m")
    assert spec.input_names == (*pad, "yaw_sin", "yaw_cos", "altitude_m")
    assert spec.n_inputs == 5
    assert FeatureSpec("raw").input_names == (*pad, "yaw_rad", "altitude_m")


def test_state_vector_values_in_spec_order() -> None:
    x = state_vector((1.5, -0.5, 0.2), math.pi / 2, 3.0, FeatureSpec("sincos"))
    assert x == pytest.approx((1.5, -0.5, 1.0, 0.0, 3.0), abs=1e-12)
    assert state_vector((1.5, -0.5), 0.3, 3.0, FeatureSpec("raw")) == (1.5, -0.5, 0.3, 3.0)


def test_sincos_is_continuous_across_pi_raw_is_not() -> None:
    eps = 1e-4
    a = state_vector((0, 0), math.pi - eps, 1.0, FeatureSpec("sincos"))
    b = state_vector((0, 0), -math.pi + eps, 1.0, FeatureSpec("sincos"))
    assert max(abs(p - q) for p, q in zip(a, b, strict=True)) < 3 * eps
    ra = state_vector((0, 0), math.pi - eps, 1.0, FeatureSpec("raw"))
    rb = state_vector((0, 0), -math.pi + eps, 1.0, FeatureSpec("raw"))
    assert abs(ra[2] - rb[2]) > 6.0  # the documented 2π jump


@pytest.mark.parametrize(
    ("angle", "wrapped"),
    [(0.0, 0.0), (math.pi, math.pi), (-math.pi, math.pi), (1.5 * math.pi, -0.5 * math.pi),
     (-2.5 * math.pi, -0.5 * math.pi), (7.0, 7.0 - 2 * math.pi)],
)
def test_wrap_angle_into_half_open_interval(angle: float, wrapped: float) -> None:
    w = wrap_angle_rad(angle)
    assert w == pytest.approx(wrapped, abs=1e-12)
    assert -math.pi < w <= math.pi


def test_non_finite_yaw_passes_through_as_nan() -> None:
    for spec in (FeatureSpec("sincos"), FeatureSpec("raw"), FeatureSpec()):
        x = state_vector((1.0, 2.0), math.inf, 1.0, spec)
        assert all(math.isnan(v) for v in x[2:-1])
        assert x[0] == 1.0 and x[-1] == 1.0


def test_bad_pad_vector_is_rejected() -> None:
    with pytest.raises(ValueError, match="2 or 3 entries"):
        state_vector((1.0,), 0.0, 1.0)


def test_bad_encoding_names_the_key() -> None:
    with pytest.raises(ConfigError, match=r"\[yaw_encoding\].*'sincos'"):
        FeatureSpec("degrees")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"features.yaw_encoding"):
        from_mapping(FeatureSpec, {"yaw_encoding": "deg"}, prefix="features")


def test_output_axes_match_velocity_command() -> None:
    cmd = VelocityCommand(1.0, 2.0, 3.0, 4.0)
    assert OUTPUT_NAMES == ("forward_mps", "right_mps", "down_mps", "yaw_rate_rad_s")
    assert tuple(getattr(cmd, n) for n in OUTPUT_NAMES) == cmd.as_tuple()


def test_yaw_encoding_none_drops_yaw() -> None:
    from aerolearn.learning.features import FeatureSpec, state_vector

    spec = FeatureSpec(yaw_encoding="none")
    assert spec.input_names == ("pad_x_forward_m", "pad_y_right_m", "altitude_m")
    a = state_vector((0.5, -0.2, 1.0), 0.3, 1.2, spec)
    b = state_vector((0.5, -0.2, 1.0), -2.9, 1.2, spec)
    assert a == b == (0.5, -0.2, 1.2)


def test_velocity_features_extend_the_paper_inputs_in_a_fixed_order() -> None:
    base = ("pad_x_forward_m", "pad_y_right_m", "altitude_m")
    veh = ("vel_forward_mps", "vel_right_mps", "vel_down_mps")
    pad = ("pad_rel_vel_forward_mps", "pad_rel_vel_right_mps")
    assert FeatureSpec().velocity == "none" and FeatureSpec().input_names == base
    assert FeatureSpec(velocity="vehicle").input_names == (*base, *veh)
    assert FeatureSpec(velocity="pad_relative").input_names == (*base, *pad)
    assert FeatureSpec(velocity="both").input_names == (*base, *veh, *pad)
    assert FeatureSpec("sincos", "both").n_inputs == 10
    with pytest.raises(ConfigError, match=r"features.velocity"):
        from_mapping(FeatureSpec, {"velocity": "pad"}, prefix="features")


def test_velocity_features_are_in_the_heading_frame() -> None:
    """Heading east (yaw π/2): the vehicle flying north at 1 m/s moves left (-right) at
    1 m/s; the pad driving east at 0.5 m/s is, relative to the vehicle, 0.5 m/s ahead and
    1 m/s to the right."""
    yaw = math.pi / 2
    x = state_vector((1.0, 0.5, 0.9), yaw, 2.0, FeatureSpec(velocity="both"),
                     vel_ned_mps=(1.0, 0.0, 0.2), pad_vel_ned_mps=(0.0, 0.5))
    assert x[:3] == (1.0, 0.5, 2.0)
    np.testing.assert_allclose(x[3:], (0.0, -1.0, 0.2, 0.5, 1.0), atol=1e-12)
    veh_only = state_vector((1.0, 0.5), yaw, 2.0, FeatureSpec(velocity="vehicle"),
                            vel_ned_mps=(1.0, 0.0, 0.2))
    np.testing.assert_allclose(veh_only[3:], (0.0, -1.0, 0.2), atol=1e-12)
    # the paper's inputs ignore velocities entirely, given or not
    assert state_vector((1.0, 0.5), yaw, 2.0, FeatureSpec(), (9.0, 9.0, 9.0)) == (1.0, 0.5, 2.0)


def test_state_matrix_equals_state_vector_row_by_row() -> None:
    rng = np.random.default_rng(4)
    n = 7
    rel, yaw, alt = rng.normal(size=(n, 3)), rng.uniform(-4, 4, n), rng.uniform(0, 3, n)
    vel, padv = rng.normal(size=(n, 3)), rng.normal(size=(n, 2))
    for yaw_enc in ("none", "sincos", "raw"):
        for vel_enc in ("none", "vehicle", "pad_relative", "both"):
            spec = FeatureSpec(yaw_enc, vel_enc)  # type: ignore[arg-type]
            m = state_matrix(rel, yaw, alt, spec, vel, padv)
            assert m.shape == (n, spec.n_inputs)
            for i in range(n):
                ref = state_vector(rel[i], yaw[i], alt[i], spec, vel[i], padv[i])
                np.testing.assert_allclose(m[i], ref, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="need the velocities"):
        state_matrix(rel, yaw, alt, FeatureSpec(velocity="pad_relative"), vel)


def test_unknown_pad_velocity_passes_through_as_nan() -> None:
    """Before the first camera fix the filter has no velocity: NaN, which the tick holds."""
    x = state_vector((1.0, 0.5), 0.0, 2.0, FeatureSpec(velocity="pad_relative"),
                     vel_ned_mps=(0.1, 0.0, 0.0))
    assert all(math.isnan(v) for v in x[3:])


def test_offline_training_refuses_a_dataset_of_another_feature_set(tmp_path: Path) -> None:
    """sincos yaw and pad-relative velocity both give 5 inputs: the recorded names decide."""
    from aerolearn.commands import load_buffer
    from aerolearn.core.errors import AerolearnError
    from aerolearn.core.types import EpisodeKind, Sample, Source
    from aerolearn.data.recorder import Recorder

    recorded = FeatureSpec("sincos")
    with Recorder.open(tmp_path, recorded.n_inputs, state_names=recorded.input_names) as rec:
        rec.begin_episode(EpisodeKind.DEMONSTRATION)
        for k in range(5):
            rec.record(Sample(0.02 * k, 0, k, EpisodeKind.DEMONSTRATION, Source.HUMAN,
                              (1.0, 0.0, 0.0, 1.0, 2.0), (0.1, 0.0, 0.2, 0.0)))
        rec.end_episode(None)
    assert len(load_buffer(tmp_path, 5, recorded.input_names)) == 5
    vel = FeatureSpec(velocity="pad_relative")
    assert vel.n_inputs == recorded.n_inputs
    with pytest.raises(AerolearnError, match="pad_rel_vel_forward_mps.*velocity"):
        load_buffer(tmp_path, vel.n_inputs, vel.input_names)
