"""Policy input/output vectors: encodings, wrap-around, validation."""

import math

import pytest

from aerolearn.core.config import from_mapping
from aerolearn.core.errors import ConfigError
from aerolearn.core.types import VelocityCommand
from aerolearn.learning.features import OUTPUT_NAMES, FeatureSpec, state_vector, wrap_angle_rad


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
