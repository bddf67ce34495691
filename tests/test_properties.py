"""Property-based tests (hypothesis) of the public math and of config validation."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.common.projective import apply_homography
from pipeline.errors import ConfigError
from pipeline.vision.geometry import estimate_homography
from pipeline.workflow.registry import config_model, load_config

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


@settings(max_examples=150, deadline=None)
@given(
    corner_shift=st.lists(st.floats(-80, 80), min_size=8, max_size=8),
    n=st.integers(4, 40),
    seed=st.integers(0, 2**31 - 1),
)
def test_well_conditioned_correspondences_recover_their_homography(corner_shift, n, seed):
    import cv2

    src = np.array([[0, 0], [639, 0], [639, 479], [0, 479]], np.float32)
    dst = src + np.asarray(corner_shift, np.float32).reshape(4, 2)
    H = cv2.getPerspectiveTransform(src, dst)
    rng = np.random.default_rng(seed)
    pts = rng.uniform([20, 20], [620, 460], size=(n, 2))
    est = estimate_homography(pts, apply_homography(H, pts))
    if not est:  # only a degenerate draw may fail, and then with a reason
        assert est.reason and est.H is None
        return
    grid = rng.uniform([0, 0], [640, 480], size=(50, 2))
    np.testing.assert_allclose(apply_homography(est.H, grid), apply_homography(H, grid), atol=1e-5)


@settings(max_examples=300, deadline=None)
@given(pts=st.lists(st.tuples(finite, finite, finite, finite), min_size=0, max_size=12), refine=st.booleans())
def test_arbitrary_points_give_a_finite_h_or_a_reason(pts, refine):
    arr = np.asarray(pts, dtype=np.float64).reshape(-1, 4)
    est = estimate_homography(arr[:, :2], arr[:, 2:], refine=refine)
    if est:
        assert np.all(np.isfinite(est.H)) and np.all(np.isfinite(est.residuals_px))
    else:
        assert isinstance(est.reason, str) and est.reason and est.H is None


def _keys(model) -> list[tuple[str, ...]]:
    out = []
    for name, field in model.model_fields.items():
        sub = field.annotation
        if isinstance(sub, type) and hasattr(sub, "model_fields"):
            out += [(name, *k) for k in _keys(sub)]
        elif name != "scenes":
            out.append((name,))
    return out


KEYS = _keys(config_model())
values = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**6), 10**6),
    st.floats(allow_nan=True),
    st.text(max_size=8),
    st.lists(st.floats(-5, 5), max_size=4),
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(key=st.sampled_from(KEYS + [("homography", "no_such_key"), ("no_such_section",)]), value=values)
def test_random_config_mutations_are_accepted_or_refused_by_key(key, value):
    data = {"scenes": {"s": {"source": "synthetic"}}}
    node = data
    for part in key[:-1]:
        node = node.setdefault(part, {})
    node[key[-1]] = value
    try:
        load_config(data, "fuzz.yaml")
    except ConfigError as err:
        assert ".".join(key) in str(err) or key[0] in str(err), str(err)
