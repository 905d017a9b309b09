"""Point-cloud metrology, a library: fits, registration, the thesis' error measures, ISO-style characteristics,
depth-estimation metrics, ROIs and multi-view fusion. NumPy / SciPy, with Open3D loaded only by the functions
that use it; metres throughout. It imports no sensor, no renderer and no study (the thesis study that uses it
is :mod:`simsensors.studies.thesis`).
"""

from .depth_scores import BinnedRmse, DepthMetrics, depth_metrics, rmse_per_bin
from .fits import (PlaneFit, SphereFit, fit_plane_lmeds, fit_plane_lsq, fit_plane_ransac, fit_sphere_lsq,
                   fit_sphere_ransac)
from .iso import (
    PROBING_SHELL_HALF_WIDTH,
    VDI_TRIM_FRACTION,
    ProbingResult,
    SpacingDeviations,
    flatness,
    flatness_fit,
    probing_form,
    probing_size,
    probing_crop,
    sphere_probing,
    sphere_spacing_deviations,
)
from .measures import (
    ConcaveProfileResult,
    DistanceStats,
    FlatFormResult,
    concave_profile_error,
    density,
    distance_error,
    flat_form_error,
    multiview_fusion_error,
    planarity_rmse,
    plane_rmse_to_truth,
    point_to_mesh_distance,
    points_in_polygon,
    register_to_mesh,
    sample_mesh_surface,
    sphere_radius_error,
    sphere_spacing_error,
)
from .multiview import PIPELINES, evaluate_scan, open3d_fusion, thesis_fusion
from .roi import ROI_METHODS, Roi, select_roi
from .registration import (
    IcpResult,
    ScaledIcpResult,
    Similarity,
    apply_transform,
    icp,
    scaled_icp,
    similarity_from_correspondences,
)

__all__ = [
    # fits
    "SphereFit",
    "PlaneFit",
    "fit_sphere_lsq",
    "fit_sphere_ransac",
    "fit_plane_lsq",
    "fit_plane_ransac",
    "fit_plane_lmeds",
    # registration
    "IcpResult",
    "ScaledIcpResult",
    "Similarity",
    "apply_transform",
    "icp",
    "similarity_from_correspondences",
    "scaled_icp",
    # measures
    "DistanceStats",
    "FlatFormResult",
    "ConcaveProfileResult",
    "sphere_radius_error",
    "sphere_spacing_error",
    "distance_error",
    "flat_form_error",
    "concave_profile_error",
    "points_in_polygon",
    "sample_mesh_surface",
    "point_to_mesh_distance",
    "multiview_fusion_error",
    "register_to_mesh",
    "planarity_rmse",
    "plane_rmse_to_truth",
    "density",
    # ISO 10360-13 / VDI/VDE 2634-2
    "PROBING_SHELL_HALF_WIDTH",
    "VDI_TRIM_FRACTION",
    "ProbingResult",
    "SpacingDeviations",
    "probing_crop",
    "sphere_probing",
    "probing_form",
    "probing_size",
    "sphere_spacing_deviations",
    "flatness",
    "flatness_fit",
    # ROIs, multi-view fusion
    "ROI_METHODS",
    "Roi",
    "select_roi",
    "PIPELINES",
    "thesis_fusion",
    "open3d_fusion",
    "evaluate_scan",
    # depth metrics
    "DepthMetrics",
    "BinnedRmse",
    "depth_metrics",
    "rmse_per_bin",
]
