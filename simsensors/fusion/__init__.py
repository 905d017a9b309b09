"""Depth fusion: a metric but distorted depth sensor (Pepper's Xtion) with dense monocular depth.

* :func:`fusion_v2` - the Pepper paper's FusionV2 (similarity alignment by scaled ICP, per-point
  RANSAC planarity, selection by a planarity threshold).
* :func:`fusion_v1` - a reconstruction of the earlier, strict FusionV1 (for comparison).
* :mod:`simsensors.fusion.planarity` - the vectorised per-point planarity measure.

The Pepper study that uses them is an application: :mod:`simsensors.studies.pepper`.
"""
from .fusion import (Alignment, FusionResult, FusionV1Params, FusionV2Params, Source, estimate_similarity,
                     fusion_v1, fusion_v2, register_depth, select_sources, uniform_sample)
from .planarity import PlanarityParams, planarity_grid, planarity_points

__all__ = ["fusion_v1", "fusion_v2", "FusionV1Params", "FusionV2Params", "FusionResult", "Alignment", "Source",
           "register_depth", "uniform_sample", "estimate_similarity", "select_sources", "PlanarityParams",
           "planarity_grid", "planarity_points"]
