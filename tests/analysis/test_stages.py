"""Preprocessing stages: validation before running, hashing, never mutating, each stage's physics."""

from __future__ import annotations

import numpy as np
import pytest

from ehd_pipeline.analysis import stages as st
from ehd_pipeline.analysis import synthetic as syn
from ehd_pipeline.data import ForceCurve
from ehd_pipeline.errors import ConfigError, MissingMetadataError

FULL = [
    "force",
    "split",
    "baseline",
    "velocity",
    {"stage": "contact", "options": {"method": "manual", "position": 2e-6, "uncertainty": 1e-9}},
    "separation",
]


def test_every_stage_is_listed_with_options_and_requirements():
    assert list(st.STAGES) == ["force", "split", "baseline", "velocity", "contact", "separation"]
    for stage in st.STAGES.values():
        for req in stage.requires:
            assert req in st.STAGES
        for opt in stage.options:
            opt.validate(opt.default, stage.name)  # defaults are valid


def test_invalid_order_is_refused_before_running_naming_stage_and_need():
    with pytest.raises(ConfigError, match=r"stage 'baseline' requires 'split'.*move 'split'"):
        st.validate_pipeline(["force", "baseline", "split"])
    with pytest.raises(ConfigError, match=r"stage 'separation' requires 'contact'.*add 'contact'"):
        st.validate_pipeline(["force", "split", "baseline", "separation"])
    # the drainage-fit contact method needs the velocity stage as well
    with pytest.raises(ConfigError, match="requires 'velocity'"):
        st.validate_pipeline(
            [
                "force",
                "split",
                "baseline",
                {"stage": "contact", "options": {"method": "drainage_fit"}},
            ]
        )
    # nothing ran: a curve that would fail in 'force' (no spring constant) is not touched
    curve = syn.contact_curve().with_metadata()
    bad = ForceCurve(
        curve.columns, {k: v for k, v in curve.metadata.items() if k != "spring_constant"}
    )
    with pytest.raises(ConfigError):
        st.run_pipeline(bad, ["force", "baseline"])


@pytest.mark.parametrize(
    "pipeline, match",
    [
        (["nonsense"], "unknown stage 'nonsense'"),
        ([{"stage": "baseline", "options": {"fractoin": 0.2}}], "unknown option.*'fractoin'"),
        (
            [
                {"stage": "force"},
                {"stage": "split"},
                {"stage": "baseline", "options": {"fraction": 1.5}},
            ],
            "'fraction' must be <= 1",
        ),
        ([{"stage": "force", "options": {"height": "sideways"}}], "must be one of"),
        (["force", "force"], "listed twice"),
        ([], "empty"),
        (
            [
                {"stage": "force"},
                {"stage": "split"},
                {"stage": "baseline"},
                {"stage": "contact", "options": {"method": "ehd"}},
            ],
            "needs the option youngs_modulus",
        ),
        (
            [
                {"stage": "force"},
                {"stage": "split"},
                {"stage": "baseline"},
                {"stage": "contact", "options": {"method": "manual"}},
            ],
            "needs option",
        ),
    ],
)
def test_invalid_pipelines(pipeline, match):
    with pytest.raises(ConfigError, match=match):
        st.validate_pipeline(pipeline)


def test_hash_is_stable_canonical_and_sensitive_to_options():
    h1 = st.pipeline_hash(FULL)
    assert h1 == st.pipeline_hash(list(FULL))
    assert len(h1) == 64
    # defaults written out give the same hash as defaults left implicit
    explicit = [{"stage": "force", "options": {"height": "auto"}}] + FULL[1:]
    assert st.pipeline_hash(explicit) == h1
    changed = FULL[:2] + [{"stage": "baseline", "options": {"fraction": 0.31}}] + FULL[3:]
    assert st.pipeline_hash(changed) != h1
    other_contact = (
        FULL[:4]
        + [
            {
                "stage": "contact",
                "options": {"method": "manual", "position": 2e-6, "uncertainty": 2e-9},
            }
        ]
        + FULL[5:]
    )
    assert st.pipeline_hash(other_contact) != h1
    # the hash travels with the result, and is the sha256 of the canonical JSON
    prep = st.run_pipeline(syn.contact_curve(seed=1), FULL)
    import hashlib

    assert prep.pipeline_hash == h1
    assert hashlib.sha256(st.canonical_json(prep.stages).encode()).hexdigest() == h1


def test_raw_curve_is_never_modified():
    curve = syn.contact_curve(tilt=1e-4, seed=2)
    before = {k: np.array(v) for k, v in curve.columns.items()}
    prep = st.run_pipeline(curve, FULL)
    for k, v in before.items():
        np.testing.assert_array_equal(curve.columns[k], v)
    assert prep.curve is curve
    assert not prep.force.flags.writeable and not prep.separation.flags.writeable


def test_force_stage_spring_constant_and_sensitivity():
    curve = syn.contact_curve(seed=3).with_metadata(sensitivity=50e-9)
    p = st.run_pipeline(curve, ["force"])
    np.testing.assert_allclose(p.force, curve.deflection * 0.05)
    p2 = st.run_pipeline(
        curve, [{"stage": "force", "options": {"spring_constant": 0.1, "sensitivity": 60e-9}}]
    )
    np.testing.assert_allclose(p2.force, curve.deflection * 1.2 * 0.1)
    no_s = syn.contact_curve(seed=3)
    with pytest.raises(MissingMetadataError, match="sensitivity"):
        st.run_pipeline(no_s, [{"stage": "force", "options": {"sensitivity": 60e-9}}])


def test_split_at_turning_point_without_segment_labels():
    curve = syn.contact_curve(seed=4)
    unlabeled = curve.replace_columns(segment=np.zeros(len(curve), dtype=np.int8))
    p = st.run_pipeline(unlabeled, ["force", "split"])
    assert p.info["split"]["method"] == "turning_point"
    np.testing.assert_array_equal(p.approach, curve.segment == 0)
    np.testing.assert_array_equal(p.retract, curve.segment == 1)


def test_baseline_removes_offset_and_tilt_and_reports_drag_not_force():
    # a tiny sphere: the drainage force is negligible, the body drag is not
    c = 3e-6  # N s/m
    v = 5e-6  # m/s
    curve = syn.drainage_curve(
        v,
        radius=5e-8,
        drag_coefficient=c,
        tilt=2e-4,
        offset=3e-10,
        noise=2e-12,
        z_far=1.5e-6,
        z_near=50e-9,
        seed=5,
    )
    p = st.run_pipeline(
        curve, ["force", "split", {"stage": "baseline", "options": {"fraction": 0.5}}]
    )
    b = p.baseline
    assert b.drag_coefficient == pytest.approx(c, rel=0.02)
    assert b.drag_force_approach == pytest.approx(c * v, rel=0.02)
    assert b.drag_force_retract == pytest.approx(-c * v, rel=0.02)
    # 'keep': the drag stays in the force with opposite signs; offset and tilt are gone
    far_a = p.approach & (p.height > p.height.max() - 0.5 * np.ptp(p.height))
    far_r = p.retract & (p.height > p.height.max() - 0.5 * np.ptp(p.height))
    assert np.mean(p.force[far_a]) == pytest.approx(c * v, rel=0.03)
    assert np.mean(p.force[far_r]) == pytest.approx(-c * v, rel=0.03)
    assert abs(np.polyfit(p.height[far_a], p.force[far_a], 1)[0]) < 2e-6
    assert b.noise("approach") == pytest.approx(2e-12, rel=0.15)
    # 'subtract': each segment's own offset is removed, drag still reported
    p2 = st.run_pipeline(
        curve,
        ["force", "split", {"stage": "baseline", "options": {"fraction": 0.5, "drag": "subtract"}}],
    )
    assert abs(np.mean(p2.force[far_a])) < 0.05 * c * v
    assert p2.baseline.drag_coefficient == pytest.approx(c, rel=0.02)


def test_velocity_is_the_sphere_velocity_not_the_piezo_speed():
    v, k, R, mu = 10e-6, 0.1, 10e-6, 1e-3
    surf = syn.SurfaceParameters(
        debye_length=10e-9, surface_potential_1=-0.05, surface_potential_2=-0.05
    )
    curve = syn.drainage_curve(
        v,
        surface=surf,
        seed=6,
        noise=0.0,
        z_near=5e-9,
        spring_constant=k,
        radius=R,
        viscosity=mu,
        contact_height=1e-5,
    )
    p = st.run_pipeline(
        curve, ["force", "split", {"stage": "baseline", "options": {"tilt": "common"}}, "velocity"]
    )
    np.testing.assert_allclose(p.piezo_velocity[p.approach][10:-10], -v, rtol=1e-6)
    # the true dD/dt from the force balance k (D - z) = F_s + 6 pi mu R^2 (-dD/dt)/D
    z = curve.height_piezo - 1e-5
    D = z + curve.deflection
    net = k * (D - z) - syn.conservative_force(D, R, surf)
    true = -net * D / (6 * np.pi * mu * R**2)
    a = np.flatnonzero(p.approach)[10:-10]
    assert np.median(p.velocity[a][:200]) == pytest.approx(-v, rel=1e-3)  # far: as the piezo
    assert abs(true[a][-1]) < 0.7 * v  # near: slowed down
    np.testing.assert_allclose(p.velocity[a], true[a], rtol=0, atol=0.01 * v)


def test_separation_sign_convention():
    curve = syn.contact_curve(seed=7, noise=1e-13)
    p = st.run_pipeline(curve, FULL)
    # positive out of contact, ~0 in hard contact
    assert np.all(p.separation[p.approach][:100] > 0)
    tail = p.separation[p.approach][-50:]
    assert np.all(np.abs(tail) < 1e-9)
