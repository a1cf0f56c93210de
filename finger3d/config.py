"""Configuration dataclasses, one per stage, and ``PipelineConfig`` holding them.

Every tunable parameter of the pipeline is a field here (the app puts sliders on them).
Configs are frozen; derive a changed one with ``dataclasses.replace``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from .units import NETWORK_RIDGE_PERIOD_PX, PERIOD_RULE_TARGET_PX

ASSETS_DIR = Path(__file__).resolve().parent.parent / "assets"


@dataclass(frozen=True)
class PreprocessConfig:
    """Paper section 3.1: segmentation, CLAHE, period-based scaling, yaw correction.

    Lengths are in *input* pixels unless marked otherwise; angles in degrees, counter-clockwise
    as seen on screen. See ``finger3d.preprocess`` for the steps.
    """

    # segmentation
    segmentation_threshold: float | None = None  # grey level in (0, 1); None = Otsu
    smoothing_sigma_px: float | None = None      # Gaussian blur before thresholding (input px);
                                                 # None = half the coarse ridge period
    hysteresis_fraction: float = 0.5             # grow into pixels above bg + f (thr - bg); 1 = off
    hysteresis_reach: float = 0.06               # ... at most this x sqrt(finger area) from the core
    border_smoothing_px: int | None = None       # open/close radius of the mask (input px);
                                                 # None = 4% of sqrt(finger area)
    min_contrast: float = 0.04                   # 1..99 percentile grey range below = "uniform"
    min_finger_area_fraction: float = 0.01       # smaller largest region = "no finger"
    analysis_max_side_px: int = 640              # segmentation and axis run on a copy this long
    # enhancement
    clahe_clip_limit: float = 2.0
    clahe_tile_size: int = 8                     # tiles per side of the CLAHE grid
    # scale: one preprocessed px is 0.05 mm. Where the camera's sampling of the finger is
    # known (input_ppi, a rig profile, fixed_scale) it alone sets the scale and the period is a
    # measurement; else the period rule scales the central disk's period to the target
    input_ppi: float | None = None               # px per inch on the finger in the photo
    target_ridge_period_px: float = PERIOD_RULE_TARGET_PX  # preprocessed px (9.04: the mean
                                                 # period of 500 ppi contact prints, units.py)
    central_disk_fraction: float = 0.2           # area of the period disk / area of the finger
    distal_length_widths: float = 2.0            # the "finger" for the disk: the part within this
                                                 # many finger widths of the tip (0 = whole mask)
    period_method: Literal["xsignature", "fourier", "autocorrelation"] = "xsignature"
    period_agreement: float = 1.25               # x-signature / autocorrelation further than this
                                                 # factor from the Fourier estimate: Fourier's kept
    fixed_scale: float | None = None             # preprocessed px per input px (input_ppi wins
                                                 # when both are set); None = from the period
    min_ridge_period_px: float = 3.0             # search range of the period estimate (input px)
    max_ridge_period_px: float = 40.0
    analysis_period_px: float = 7.0              # the disk is analysed shrunk to about this period
    # yaw and tip
    yaw_deg: float | None = None                 # None = estimate; else the tip direction, CCW from up
    tip_direction: Literal["auto", "up", "down", "left", "right"] = "auto"
    yaw_iterations: int = 2                      # re-fits of the mid-point line in the rotated frame
    axis_min_width_fraction: float = 0.6         # chords narrower than this x the typical width
                                                 # (the rounded tip) are left out of the line fit
    tip_end_fraction: float = 0.15               # share of the finger length examined at each end
    axis_ramp_reach: float = 0.15                # chord ends for the yaw fit move out to the end of
                                                 # the grey ramp beyond the mask, at most this x the
                                                 # finger width (0 = the mask's own chord ends)
    axis_ramp_level: float = 0.25                # ramp foot: the first step falling less than this
                                                 # share of the steepest fall before it
    # output
    margin_px: int = 16                          # padding around the finger in the output frame
    max_megapixels: float = 50.0                 # input size limit


def network_frame_preprocess() -> PreprocessConfig:
    """The preprocessing the network is trained and scored in: the period rule at the
    network's own 10 px period (its training frame), not the pipeline's 500 ppi target."""
    return PreprocessConfig(target_ridge_period_px=NETWORK_RIDGE_PERIOD_PX)


@dataclass(frozen=True)
class NetworkConfig:
    """Paper section 3.2: the gradient-estimation network used at inference."""

    weights: Path | None = None                  # None = the shipped weights in assets/weights/
    threads: int = 1                             # torch threads; on a busy 2-core machine 2
                                                 # threads ran 8x slower than 1 (OMP spin-wait)
    variant: Literal["ours", "plain", "parallel"] = "ours"
    refine: bool = True                          # apply the whole-finger refiner stored with
                                                 # the weights, if any (network.refine)
    runtime: Literal["torch", "onnxruntime"] = "onnxruntime"
                                                 # inference engine: the same weights exported
                                                 # to ONNX on first use (network.onnx_runtime;
                                                 # ~1.5x faster on one core, same maps within
                                                 # 1e-6 mm/px), or torch; torch with a warning
                                                 # when onnxruntime is not installed
    input_period_px: float | None = NETWORK_RIDGE_PERIOD_PX  # the network sees the photo
                                                 # resampled to this mean ridge period (its
                                                 # training frame), its maps are resampled back;
                                                 # None = the preprocessed frame as it is
    ridge_share_floor: float | None = None       # lift the ridges' share of the input's contrast
                                                 # to at least this (network.contrast; the
                                                 # generator's photos: 0.38-0.52, ds1's 0.19-0.30)


@dataclass(frozen=True)
class IntegrationConfig:
    """Paper section 3.3: depth from gradient."""

    method: Literal["two_path", "least_squares"] = "least_squares"
    start: Literal["min_gradient", "centroid", "centre_line"] = "centre_line"
                                                 # depth 0 and unwarp start point: the minimum
                                                 # smoothed |g| (paper), that minimum on the row
                                                 # of the finger's centroid, or the centroid
    rtol: float = 1e-3                           # least squares: CG relative residual
                                                 # (solver error ~0.0002 mm RMS at 1e-3)
    maxiter: int = 200                           # least squares: CG iteration cap
    resolution_divisor: int = 4                  # integrate on a grid this many times coarser
                                                 # (1 = full resolution); the network's gradient
                                                 # has no detail below its 8 px cells
    slope_weight: float = 0.0                    # least squares: edge weight 1 / (1 + w s^2), s
                                                 # the edge's slope; 0 = plain Poisson. The
                                                 # network's smooth gradient gains 0.001 mm from
                                                 # 0.3 (integrate's default) at +1-2 ms, so off


@dataclass(frozen=True)
class UnwarpConfig:
    """Paper section 3.4 and the comparison methods of section 4.3.2."""

    nonparametric_iterations: int = 200          # relaxation iterations on the coarse grid
    nonparametric_neighbourhood: int = 2         # neighbour offsets up to this many px
    nonparametric_coarse: int = 8                # coarsest grid step (px); halved down to 1
    nonparametric_fine_iterations: int = 3       # relaxation iterations on the full grid
    roll_deg: float | None = None                # rotate methods: None = estimate from the shape
    max_slope: float | None = 10.0               # |d depth / dx| cap (dimensionless) for arc lengths
    output_margin_px: int = 8                    # print px around the finger
    background: float = 1.0                      # print grey level outside the finger (white)


@dataclass(frozen=True)
class PipelineConfig:
    """All stages. ``finger3d.reconstruct(image, config=PipelineConfig(...))``."""

    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    integration: IntegrationConfig = field(default_factory=IntegrationConfig)
    unwarp: UnwarpConfig = field(default_factory=UnwarpConfig)
