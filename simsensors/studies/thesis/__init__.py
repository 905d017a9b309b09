"""The simulated thesis study (an application of the library): every experiment, for every sensor and preset,
measured and reported.

The thesis: F. Čacký, "Creation of 3D model using common depth sensors and its limitations", bachelor's
thesis, Czech Technical University in Prague, Faculty of Information Technology, 2022 (artefacts: section
3.2; measures: sections 3.3-3.7; measurements: chapter 4; results: chapter 5).

``simsensors study thesis [--quick] [--sensors ...] [--jobs N] --out DIR`` calls
:func:`run_thesis_study`. The runner

1. discovers the experiments from the built-in scenes (``ss.list_scenes()`` and each scene's ``meta``:
   study ``"thesis"``, experiment ``spheres | board | wall | cuboid | pedal``), so new scenes and
   sensors join automatically, and keeps the configurations of :data:`QUICK_CONFIGS` with ``quick``;
2. plans one *unit* per (experiment, sensor, preset, scene): capture(s), ROI, measures;
3. runs the units in worker processes (``spawn``; inner thread pools of Dr.Jit, OpenCV and OpenMP
   capped so the workers do not oversubscribe the cores), with a progress bar; the units of one
   (experiment, sensor, scene) run together in one worker under :func:`simsensors.render.render_memo`,
   so presets that change only the processing (the D415's three, the OAK-D-Lite's two) render once
   (bit for bit the same parts; the pedal presets are captured in lockstep, frame by frame, so one
   frame's render serves them all while it is fresh);
4. writes each unit's result atomically to ``DIR/parts/<key>.json`` (plus ``.npz`` data for figures), so
   an interrupted study resumes where it stopped (a part is reused when its configuration fingerprint
   matches, which includes a hash of the package's sources: parts of other code are never reused);
5. merges the parts into ``DIR/results.csv`` (long format, one measured value per row, millimetres) and
   ``DIR/status.csv``, and writes the figures, the findings against the thesis' results (its chapter 5) and
   ``DIR/report.html``
   (:mod:`simsensors.studies.thesis.report`).

Sensors or experiments that cannot run are skipped with the reason recorded (``status.csv`` and the
report), never silently. Units that raise are recorded as errors and rerun on the next call.

ROIs (:mod:`simsensors.metrology.roi`, ``StudyConfig.roi``): ``"truth"`` (default) takes the artefact's
pixels from the truth instance masks (a board or wall: its front face, cut to the board-sized ROI of the
scene meta; the pedal: its pixels more than ``PEDAL_MIN_HEIGHT_M`` above the test bed, i.e. with the
background segmented out as the thesis did); ``"segment"`` thresholds colour where the sensor delivers a
colour image on its depth grid and depth otherwise (for a board, depth and intensity where the sensor has an
amplitude image: the ToF), as the thesis did per camera; under segmentation a wall shot takes the ROI mask
of the board shot at the same distance and angle (the thesis' section 4.5).

Measures per experiment (thesis sections 3.4-3.7; functions of :mod:`simsensors.metrology`):

========  ===================================================================================
spheres   E_r, E_s (RANSAC + least-squares sphere fits), PF, PS, SD (ISO-style LSQ on the points
          in the probing crop, a shell about the RANSAC sphere, :func:`iso.probing_crop`),
          probing_cropped (share of the ROI points outside that crop), points per sphere, failed fits
board     E_d (thesis definition, signed, d - z), E_d_vs_truth (mean of true minus measured z over
wall      the same points: the sensor's own bias without the perspective weighting of a tilted
          plane), E_f with its spread (E_f_std, E_f_q1, E_f_median, E_f_q3, E_f_p05, E_f_p95), E_f_z
          (the thesis' own formula: distance along z, E_f / |n_z|), F,
          valid_share (valid share of the ROI)
cuboid    E_p (ICP of the top face to the model, nearest model point in x-y), pocket_depth
          (median measured depth of the pocket), pocket_points
pedal     E_m per fusion pipeline (thesis, open3d, true_poses), E_m_median, E_m_sampled,
          registration_fitness, frames_lost, pipeline_time; E_m is the mean exact point-to-mesh
          distance (the dense-sampling limit of the thesis' nearest-sample distance, E_m_sampled)
========  ===================================================================================
"""
from __future__ import annotations

from .plan import (
                   EXPERIMENTS,
                   QUICK_CONFIGS,
                   QUICK_PEDAL_FRAMES,
                   QUICK_PRESETS,
                   RESULT_COLUMNS,
                   StudyConfig,
                   Unit,
                   capture_seed,
                   discover_experiments,
                   plan_units,
)
from .run import read_results, rewrite_thesis_report, run_thesis_study, run_unit, run_unit_group

__all__ = ["EXPERIMENTS", "RESULT_COLUMNS", "QUICK_CONFIGS", "QUICK_PEDAL_FRAMES", "QUICK_PRESETS", "StudyConfig",
           "Unit", "capture_seed", "discover_experiments", "plan_units", "run_unit", "run_unit_group",
           "run_thesis_study", "read_results", "rewrite_thesis_report"]
