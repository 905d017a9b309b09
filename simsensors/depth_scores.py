"""Standard depth-estimation metrics (Eigen et al. style) between a predicted and a true depth map.

A pixel takes part when both depths are finite and positive (and the optional mask is True).
Depths in metres.

A low module (numpy only): the monocular sensor checks its calibration with it
(:func:`simsensors.sensors.monocular.nyu_like_metrics`) and :mod:`simsensors.metrology` exports it, so that
neither package imports the other.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["DepthMetrics", "BinnedRmse", "depth_metrics", "rmse_per_bin"]


@dataclass(frozen=True)
class DepthMetrics:
    """Depth-estimation errors over the valid pixels.

    Attributes
    ----------
    rmse_m : float, metres
        sqrt(mean((d - d*)^2)).
    rmse_log : float
        sqrt(mean((ln d - ln d*)^2)).
    abs_rel : float
        mean(|d - d*| / d*).
    sq_rel : float, metres
        mean((d - d*)^2 / d*).
    delta1, delta2, delta3 : float
        Share of pixels with max(d / d*, d* / d) < 1.25, 1.25^2, 1.25^3.
    n_valid : int
    """

    rmse_m: float
    rmse_log: float
    abs_rel: float
    sq_rel: float
    delta1: float
    delta2: float
    delta3: float
    n_valid: int

    def as_dict(self) -> dict:
        return asdict(self)


def _valid_pairs(pred_m, gt_m, mask=None) -> tuple[np.ndarray, np.ndarray]:
    pred = np.asarray(pred_m, dtype=np.float64)
    gt = np.asarray(gt_m, dtype=np.float64)
    if pred.shape != gt.shape:
        raise ValueError(f"pred_m {pred.shape} and gt_m {gt.shape} must have the same shape")
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(pred) & np.isfinite(gt) & (pred > 0) & (gt > 0)
    if mask is not None:
        m = np.asarray(mask)
        if m.shape != pred.shape:
            raise ValueError(f"mask {m.shape} must have the shape of pred_m {pred.shape}")
        if m.dtype != bool:
            raise ValueError(f"mask must be boolean, got dtype {m.dtype}")
        valid &= m
    return pred[valid], gt[valid]


def depth_metrics(pred_m, gt_m, mask=None) -> DepthMetrics:
    """RMSE, RMSE(log), AbsRel, SqRel and threshold accuracies of a depth prediction.

    Parameters
    ----------
    pred_m, gt_m : array_like, same shape, metres
        Non-finite or non-positive values in either are ignored.
    mask : array_like of bool, same shape, optional
        Restricts the evaluation further.

    Returns
    -------
    DepthMetrics

    Raises
    ------
    ValueError
        Shapes differ, mask is not boolean, or no valid pixel is left.
    """
    d, g = _valid_pairs(pred_m, gt_m, mask)
    if d.size == 0:
        raise ValueError("no valid pixel (finite and positive in both maps, inside the mask)")
    err = d - g
    ratio = np.maximum(d / g, g / d)
    return DepthMetrics(
        rmse_m=float(np.sqrt(np.mean(err**2))),
        rmse_log=float(np.sqrt(np.mean((np.log(d) - np.log(g)) ** 2))),
        abs_rel=float(np.mean(np.abs(err) / g)),
        sq_rel=float(np.mean(err**2 / g)),
        delta1=float(np.mean(ratio < 1.25)),
        delta2=float(np.mean(ratio < 1.25**2)),
        delta3=float(np.mean(ratio < 1.25**3)),
        n_valid=int(d.size),
    )


@dataclass(frozen=True)
class BinnedRmse:
    """RMSE per true-depth bin.

    Attributes
    ----------
    edges_m : (B + 1,) float64, metres
    rmse_m : (B,) float64, metres
        NaN for empty bins.
    counts : (B,) int
    """

    edges_m: np.ndarray
    rmse_m: np.ndarray
    counts: np.ndarray


def rmse_per_bin(pred, gt, edges_m, mask=None) -> BinnedRmse:
    """RMSE of ``pred`` against ``gt`` in bins of the TRUE depth.

    Bins are half-open ``[e_k, e_k+1)`` except the last, which includes its upper edge;
    pixels outside ``[e_0, e_B]`` are ignored, as are invalid ones (see :func:`depth_metrics`).

    Parameters
    ----------
    pred, gt : array_like, same shape, metres
    edges_m : (B + 1,) float64, metres, strictly increasing, B >= 1
    mask : array_like of bool, optional

    Returns
    -------
    BinnedRmse
    """
    edges = np.array(edges_m, dtype=np.float64)
    if edges.ndim != 1 or edges.size < 2 or not np.all(np.isfinite(edges)) or np.any(np.diff(edges) <= 0):
        raise ValueError("edges_m must be a finite, strictly increasing 1-D array of at least 2 edges")
    d, g = _valid_pairs(pred, gt, mask)
    n_bins = edges.size - 1
    k = np.searchsorted(edges, g, side="right") - 1
    k[g == edges[-1]] = n_bins - 1
    inside = (k >= 0) & (k < n_bins)
    k = k[inside]
    se = (d[inside] - g[inside]) ** 2
    counts = np.bincount(k, minlength=n_bins)
    sums = np.bincount(k, weights=se, minlength=n_bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        rmse = np.where(counts > 0, np.sqrt(sums / np.maximum(counts, 1)), np.nan)
    for a in (edges, rmse, counts):
        a.setflags(write=False)
    return BinnedRmse(edges, rmse, counts)
