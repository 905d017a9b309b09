"""A user's tests against simsensors (docs/testing.md): exact truth on the ideal sensor, a D415 sphere."""
import pytest

from simsensors.testing import assert_plane, assert_sphere, surface_mask


def test_board_front_face_is_its_plane(ss_capture):
    frame = ss_capture("board_demo", "ideal", width=160, height=120)
    assert_plane(frame, surface_mask(frame, "front"), normal_tol_deg=1e-4, offset_tol_m=1e-6)


@pytest.mark.ss_sensor("d415")
def test_d415_measures_the_sphere(ss_capture):
    frame = ss_capture("board_demo", "d415", seed=0)                  # 1280 x 720, the device's default
    sphere = surface_mask(frame, "sphere", erode_px=2)                 # off its outline, which bleeds
    fit = assert_sphere(frame, frame.within_band(sphere, band_m=0.005), centre_tol_m=0.002, radius_tol_m=0.001)
    assert fit["n_points"] > 1000
