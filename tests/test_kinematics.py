"""Two-link inverse kinematics against the seed's printed angles, FK round trips, refusals."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.arm.kinematics import forward_kinematics, inverse_kinematics, wrap_angle
from pipeline.common import seed001


@pytest.mark.parametrize("name", list(seed001.TARGETS))
def test_seed_angles_are_reproduced(name):
    """Seed 001 prints the joint angles its IK gave for its computed target coordinates."""
    ref = seed001.TARGETS[name]
    sol = inverse_kinematics(*ref["computed_cm"], seed001.L1_CM, seed001.L2_CM, elbow="plus")
    assert sol
    np.testing.assert_allclose(np.degrees(sol.q), ref["angles_deg"], atol=1e-3)


@settings(max_examples=200, deadline=None)
@given(
    r=st.floats(0.05, 0.995),
    phi=st.floats(-np.pi, np.pi),
    L1=st.floats(1.0, 50.0),
    ratio=st.floats(0.2, 1.0),
    elbow=st.sampled_from(["plus", "minus"]),
)
def test_ik_then_fk_returns_the_target(r, phi, L1, ratio, elbow):
    L2 = L1 * ratio
    r_in, r_out = abs(L1 - L2), L1 + L2
    rad = r_in + (r_out - r_in) * r
    x, y = rad * np.cos(phi), rad * np.sin(phi)
    sol = inverse_kinematics(x, y, L1, L2, elbow=elbow, rim_tol=1e-9)
    assert sol, sol.reason
    np.testing.assert_allclose(forward_kinematics(sol.q, L1, L2), [x, y], atol=1e-9 * max(1.0, L1))
    np.testing.assert_allclose(forward_kinematics(sol.q_other, L1, L2), [x, y], atol=1e-9 * max(1.0, L1))
    assert (np.sin(sol.q[1]) >= 0) == (elbow == "plus")


def test_elbows_mirror_each_other_about_the_target_ray():
    sol = inverse_kinematics(20.0, 10.0, 15.0, 15.0, elbow="plus")
    assert sol.q[1] == pytest.approx(-sol.q_other[1])
    ray = np.arctan2(10.0, 20.0)
    # the two elbows sit symmetrically about the base-target line
    assert wrap_angle(sol.q[0] - ray) == pytest.approx(-wrap_angle(sol.q_other[0] - ray))


@pytest.mark.parametrize(
    "target, reason",
    [((31.0, 0.0), "outside the reachable annulus 0 <= r <= 30"), ((30.0, 0.0), "rim"), ((0.0, 0.0), "rim")],
    ids=["beyond reach", "stretched", "folded"],
)
def test_unreachable_and_singular_targets_are_refused(target, reason):
    sol = inverse_kinematics(*target, 15.0, 15.0, rim_tol=1e-3)
    assert not sol and sol.q is None
    assert reason in sol.reason


def test_inner_hole_of_unequal_links():
    sol = inverse_kinematics(2.0, 0.0, 15.0, 10.0)
    assert not sol and "5 <= r <= 25" in sol.reason


def test_bad_lengths_raise():
    with pytest.raises(ValueError, match="positive"):
        inverse_kinematics(1.0, 1.0, 0.0, 1.0)


def test_a_target_not_found_or_out_of_reach_is_a_refused_row_and_logged(caplog):
    """solve_targets: a target with no shape of its colour within the offset, and one beyond
    the arm's reach (|(30, 1)| = 30.0 cm > L1 + L2 = 24 cm), each give a refused row with the
    reason, and the log says so for both; a reachable one is solved."""
    import logging
    from types import SimpleNamespace

    from pipeline.arm.targets import solve_targets
    from pipeline.vision.worksheet import Shape

    shapes = [Shape("red", "circle", (10.0, 10.0), 500, 0.95), Shape("green", "circle", (20.0, 20.0), 500, 0.95)]
    sheet_cm = np.array([[10.0, 10.0], [30.0, 1.0]])
    targets = [SimpleNamespace(name="near", color="red", kind="circle", ruler_cm=(10.5, 10.0)),
               SimpleNamespace(name="absent", color="green", kind="circle", ruler_cm=(5.0, 5.0)),
               SimpleNamespace(name="far", color="green", kind="circle", ruler_cm=(30.0, 1.0))]  # fmt: skip
    with caplog.at_level(logging.INFO, logger="pipeline"):
        rows = solve_targets(shapes, sheet_cm, targets, max_offset_cm=2.0, L1=12.0, L2=12.0, elbow="plus", rim_tol=0.5)
    status = {r["target"]: r["status"] for r in rows}
    assert status == {"near": "ok", "absent": "refused", "far": "refused"}
    logged = caplog.text
    for r in rows[1:]:
        assert f"target {r['target']}: refused, {r['reason']}" in logged, logged
