"""Standard depth-estimation metrics (Eigen et al. style): :mod:`simsensors.depth_scores`, a low module
that the monocular sensor uses too, exported here with the rest of metrology."""

from __future__ import annotations

from ..depth_scores import BinnedRmse, DepthMetrics, depth_metrics, rmse_per_bin

__all__ = ["DepthMetrics", "BinnedRmse", "depth_metrics", "rmse_per_bin"]
