"""Sphere and plane fits against analytic point sets."""

import numpy as np
import pytest

from simsensors.metrology import (PlaneFit, SphereFit, fit_plane_lmeds, fit_plane_lsq, fit_plane_ransac, fit_sphere_lsq,
                                  fit_sphere_ransac)

CENTRE = np.array([0.12, -0.05, 0.65])
RADIUS = 0.015


def cap_points(rng, n, centre=CENTRE, radius=RADIUS, max_polar_deg=70.0):
    """Points on the camera-facing cap of a sphere (polar angle from -z up to ``max_polar_deg``)."""
    cos_max = np.cos(np.deg2rad(max_polar_deg))
    cos_t = rng.uniform(cos_max, 1.0, n)
    phi = rng.uniform(0.0, 2 * np.pi, n)
    sin_t = np.sqrt(1.0 - cos_t**2)
    u = np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), -cos_t], axis=1)
    return centre + radius * u


def plane_points(rng, n, normal, offset, half=0.4):
    normal = np.asarray(normal, float) / np.linalg.norm(normal)
    e1 = np.cross(normal, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 0.1:
        e1 = np.cross(normal, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    uv = rng.uniform(-half, half, size=(n, 2))
    return offset * normal + uv[:, :1] * e1 + uv[:, 1:] * e2


# --------------------------------------------------------------------------- spheres


def test_sphere_lsq_noiseless_exact():
    p = cap_points(np.random.default_rng(0), 500)
    fit = fit_sphere_lsq(p)
    assert isinstance(fit, SphereFit)
    np.testing.assert_allclose(fit.centre_m, CENTRE, atol=1e-9)
    assert abs(fit.radius_m - RADIUS) < 1e-9
    assert fit.rmse_m < 1e-9
    assert fit.inliers.all() and fit.residuals_m.shape == (500,)
    assert fit.diameter_m == pytest.approx(2 * RADIUS, abs=2e-9)


def test_sphere_lsq_noisy_within_sigma_bounds():
    rng = np.random.default_rng(1)
    n, sigma = 4000, 2e-4
    p = cap_points(rng, n, max_polar_deg=90.0)
    p = p + rng.normal(scale=sigma, size=p.shape)
    fit = fit_sphere_lsq(p)
    # On a hemisphere the parameters are a few times worse conditioned than on a full sphere;
    # 10 sigma / sqrt(N) = 3.2e-5 m is a generous, still meaningful bound.
    bound = 10 * sigma / np.sqrt(n)
    assert np.linalg.norm(fit.centre_m - CENTRE) < bound
    assert abs(fit.radius_m - RADIUS) < bound
    assert fit.rmse_m == pytest.approx(sigma, rel=0.05)


def test_sphere_distance_method_signed():
    fit = fit_sphere_lsq(cap_points(np.random.default_rng(2), 200))
    q = np.array([CENTRE + [0, 0, -2 * RADIUS], CENTRE + [0.5 * RADIUS, 0, 0]])
    np.testing.assert_allclose(fit.distance(q), [RADIUS, -0.5 * RADIUS], atol=1e-9)


def test_sphere_ransac_rejects_30_percent_outliers():
    rng = np.random.default_rng(3)
    sigma = 5e-5
    good = cap_points(rng, 1400) + rng.normal(scale=sigma, size=(1400, 3))
    bad = CENTRE + rng.uniform(-0.03, 0.03, size=(600, 3))  # 30 % outliers in a 60 mm cube
    bad = bad[np.abs(np.linalg.norm(bad - CENTRE, axis=1) - RADIUS) > 1e-3]
    p = np.vstack([good, bad])
    fit = fit_sphere_ransac(p, threshold_m=4 * sigma, iterations=400, rng=rng, radius_range_m=(0.005, 0.05))
    assert np.linalg.norm(fit.centre_m - CENTRE) < 2e-5
    assert abs(fit.radius_m - RADIUS) < 1e-5
    assert fit.inliers[: len(good)].mean() > 0.99
    assert not fit.inliers[len(good) :].any()
    # plain LSQ is ruined by the same outliers
    assert abs(fit_sphere_lsq(p).radius_m - RADIUS) > 1e-3


def test_sphere_ransac_is_deterministic_given_seed():
    p = cap_points(np.random.default_rng(4), 300) + np.random.default_rng(5).normal(scale=1e-4, size=(300, 3))
    a = fit_sphere_ransac(p, 3e-4, 100, np.random.default_rng(7))
    b = fit_sphere_ransac(p, 3e-4, 100, np.random.default_rng(7))
    np.testing.assert_array_equal(a.centre_m, b.centre_m)
    np.testing.assert_array_equal(a.inliers, b.inliers)


def test_sphere_ransac_radius_range_excludes_everything():
    p = cap_points(np.random.default_rng(6), 200)
    with pytest.raises(ValueError, match="radius_range_m"):
        fit_sphere_ransac(p, 1e-4, 50, np.random.default_rng(0), radius_range_m=(0.1, 0.2))


@pytest.mark.parametrize(
    "points, match",
    [
        (np.zeros((10, 2)), r"shape \(N, 3\)"),
        (np.zeros((3, 3)), "at least 4"),
        (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 3, 0.0]]), "degenerate"),
        (np.array([[0, 0, np.nan], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]), "non-finite"),
    ],
)
def test_sphere_bad_inputs(points, match):
    with pytest.raises(ValueError, match=match):
        fit_sphere_lsq(points)


def test_sphere_refinement_that_does_not_converge_is_an_error(monkeypatch):
    import types

    import simsensors.metrology.fits as F
    real = F.scipy_optimize.least_squares

    def stopped(*a, **k):
        sol = real(*a, **k)
        sol.success, sol.status, sol.message = False, 0, "The maximum number of function evaluations is exceeded."
        return sol
    monkeypatch.setattr(F, "scipy_optimize", types.SimpleNamespace(least_squares=stopped))
    with pytest.raises(ValueError, match="did not converge.*status 0"):
        fit_sphere_lsq(cap_points(np.random.default_rng(0), 50))


def test_sphere_lsq_of_a_flat_patch_is_a_huge_sphere_not_an_error():
    # documented: the least-squares optimum of a nearly flat patch is metres across; callers bound the radius
    rng = np.random.default_rng(1)
    flat = np.c_[rng.uniform(-0.01, 0.01, (300, 2)), 0.5 + 1e-4 * rng.standard_normal(300)]
    assert fit_sphere_lsq(flat).radius_m > 0.5


def test_ransac_bad_parameters():
    p = cap_points(np.random.default_rng(0), 50)
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="threshold_m"):
        fit_sphere_ransac(p, 0.0, 10, rng)
    with pytest.raises(ValueError, match="iterations"):
        fit_plane_ransac(p, 1e-3, 0, rng)
    with pytest.raises(TypeError, match="Generator"):
        fit_plane_ransac(p, 1e-3, 10, 42)


# --------------------------------------------------------------------------- planes


def test_plane_lsq_noiseless_exact_and_oriented():
    n_true = np.array([0.1, -0.2, 1.0]) / np.linalg.norm([0.1, -0.2, 1.0])
    p = plane_points(np.random.default_rng(10), 300, n_true, 1.5)
    fit = fit_plane_lsq(p)
    assert isinstance(fit, PlaneFit)
    np.testing.assert_allclose(fit.normal, n_true, atol=1e-12)
    assert fit.offset_m == pytest.approx(1.5, abs=1e-12)
    assert np.max(np.abs(fit.residuals_m)) < 1e-12
    # flipping the input order or sign convention does not change the orientation rule
    fit2 = fit_plane_lsq(p[::-1])
    np.testing.assert_allclose(fit2.normal, n_true, atol=1e-12)
    np.testing.assert_allclose(fit.distance(np.array([[0, 0, 0.0]])), [-1.5], atol=1e-12)


def test_plane_lsq_noisy_rmse():
    rng = np.random.default_rng(11)
    sigma = 1e-3
    p = plane_points(rng, 20000, [0, 0, 1], 2.0)
    p[:, 2] += rng.normal(scale=sigma, size=p.shape[0])
    fit = fit_plane_lsq(p)
    assert fit.rmse_m == pytest.approx(sigma, rel=0.03)
    assert np.degrees(np.arccos(fit.normal[2])) < 0.01
    assert abs(fit.offset_m - 2.0) < 5 * sigma / np.sqrt(p.shape[0])


def test_plane_ransac_rejects_30_percent_outliers():
    rng = np.random.default_rng(12)
    n_true = np.array([0.3, 0.0, 1.0]) / np.linalg.norm([0.3, 0.0, 1.0])
    good = plane_points(rng, 7000, n_true, 1.0)
    good += rng.normal(scale=5e-4, size=good.shape) * n_true
    bad = rng.uniform([-0.5, -0.5, 0.5], [0.5, 0.5, 1.5], size=(3000, 3))
    p = np.vstack([good, bad])
    fit = fit_plane_ransac(p, threshold_m=2e-3, iterations=300, rng=rng)
    assert np.degrees(np.arccos(np.clip(fit.normal @ n_true, -1, 1))) < 0.05
    assert abs(fit.offset_m - 1.0) < 1e-4
    assert fit.inliers[:7000].mean() > 0.99
    assert fit.inliers[7000:].mean() < 0.01
    assert fit.rmse_m < 6e-4


def test_plane_lmeds_holds_the_bulk_with_45_percent_outliers_and_gives_its_noise_scale():
    """LMedS needs no threshold: with 45 % of the points scattered off the plane its winner stays on the
    plane, and the robust scale of its residuals stays a few noise sigmas (the outliers do not inflate it to
    their distances, as they do a least-squares plane's)."""
    rng = np.random.default_rng(21)
    n_true = np.array([0.0, 0.2, 1.0]) / np.linalg.norm([0.0, 0.2, 1.0])
    sigma = 5e-4
    good = plane_points(rng, 5500, n_true, 2.0) + rng.normal(scale=sigma, size=(5500, 1)) * n_true
    bad = rng.uniform([-0.5, -0.5, 2.5], [0.5, 0.5, 4.5], size=(4500, 3))
    p = np.vstack([good, bad])
    fit = fit_plane_lmeds(p, iterations=300, rng=rng)
    assert np.degrees(np.arccos(np.clip(abs(fit.normal @ n_true), -1, 1))) < 0.2
    # the plane itself, not only its direction: offset within one noise sigma (measured 0.41 sigma)
    assert abs(fit.offset_m - 2.0) < sigma
    assert fit.inliers[:5500].mean() > 0.95 and fit.inliers[5500:].mean() < 0.01
    # the scale flat_form_error takes for its RANSAC threshold (robust sigma of every point's residual,
    # the 45 % outliers included): a few noise sigmas (measured 4.0), not the outliers' metres
    from simsensors.metrology.measures import _robust_sigma
    assert sigma < _robust_sigma(fit.residuals_m) < 5 * sigma
    # over all points (outliers included) the LMedS scale stays 20x below the least-squares plane's, which
    # the far cluster inflates (the old default threshold's scale)
    lsq = fit_plane_lsq(p)
    assert 20 * np.median(np.abs(fit.residuals_m)) < np.median(np.abs(lsq.residuals_m))
    with pytest.raises(ValueError, match="iterations"):
        fit_plane_lmeds(p, iterations=0, rng=rng)
    with pytest.raises(TypeError):
        fit_plane_lmeds(p, iterations=10, rng=0)


def test_plane_bad_inputs():
    with pytest.raises(ValueError, match="at least 3"):
        fit_plane_lsq(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="collinear"):
        fit_plane_lsq(np.outer(np.arange(5.0), [1.0, 2.0, 3.0]))
    with pytest.raises(ValueError, match="shape"):
        fit_plane_lsq(np.zeros((4, 3, 1)))


def test_results_are_immutable():
    fit = fit_plane_lsq(plane_points(np.random.default_rng(0), 10, [0, 0, 1], 1.0))
    with pytest.raises(Exception):
        fit.offset_m = 2.0
    with pytest.raises(ValueError):
        fit.residuals_m[0] = 1.0
